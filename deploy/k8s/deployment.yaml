# ccrd replicas. Clients reach them through the headless Service
# (service.yaml) with gRPC's own round_robin: dns:///ccrd.ccr.svc.cluster.local:50051.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: ccrd
  namespace: ccr
  labels: {app.kubernetes.io/name: ccrd}
spec:
  replicas: 3
  selector:
    matchLabels: {app.kubernetes.io/name: ccrd}
  strategy:
    type: RollingUpdate
    rollingUpdate: {maxUnavailable: 0, maxSurge: 1}
  template:
    metadata:
      labels: {app.kubernetes.io/name: ccrd}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # ccrd on SIGTERM: health NOT_SERVING at once, keeps accepting for
      # --shutdown-grace-ms (so the endpoints controller and clients see it go
      # before it refuses), then in-flight calls get --drain-timeout-s, the
      # cache is saved, exit 0. 2 s + 10 s + saving fits well inside 30 s.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: ccrd
          image: ccrd:0.1
          args:
            - --listen=0.0.0.0:50051
            - --metrics-listen=0.0.0.0:9464
            - --cache-file=/var/lib/ccrd/warm-cache.bin
            - --workers=2
            - --shutdown-grace-ms=2000
            - --drain-timeout-s=10
            # Clients re-resolve the headless Service when a connection goes
            # away: closing connections after 5 min spreads long-lived
            # clients onto replicas the autoscaler added.
            - --max-connection-age-ms=300000
            - --max-connection-age-grace-ms=60000
            # The lab's own systems (systems-configmap.yaml), the same on
            # every replica; and what clients register, kept across
            # container restarts. A by-id request that reaches a replica
            # without its system is sent again with the registration by
            # ccr's clients (docs/replicas.md), so replicas need not share it.
            - --systems-dir=/etc/ccrd/systems
            - --registrations-dir=/var/lib/ccrd/registrations
          ports:
            - {name: grpc, containerPort: 50051, protocol: TCP}
            - {name: metrics, containerPort: 9464, protocol: TCP}
          # Kubernetes' own gRPC probes (1.24+) ask grpc.health.v1.Health.
          readinessProbe:
            grpc: {port: 50051, service: ccr.v1.ModelService}
            periodSeconds: 2
            failureThreshold: 1
          livenessProbe:
            grpc: {port: 50051}
            initialDelaySeconds: 5
            periodSeconds: 10
            failureThreshold: 3
          resources:
            # Two solver threads; the cache's default bound is 256 MiB of entries.
            requests: {cpu: "2", memory: 512Mi}
            limits: {cpu: "2", memory: 1Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: cache, mountPath: /var/lib/ccrd}
            - {name: systems, mountPath: /etc/ccrd/systems, readOnly: true}
      volumes:
        # Each replica warms its own cache; it survives container restarts in
        # the pod (a crash, an OOM kill), not the pod's deletion.
        - name: cache
          emptyDir: {sizeLimit: 1Gi}
        - name: systems
          configMap: {name: ccrd-systems}
