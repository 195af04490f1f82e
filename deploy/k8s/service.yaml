# Headless: the name resolves to every ready pod's address, so a gRPC client
# with round_robin (ccr's default service config) balances over all of them
# itself; a ClusterIP would put every call of one HTTP/2 connection on one pod.
apiVersion: v1
kind: Service
metadata:
  name: ccrd
  namespace: ccr
  labels: {app.kubernetes.io/name: ccrd}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: ccrd}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, protocol: TCP}
    - {name: metrics, port: 9464, targetPort: metrics, protocol: TCP}
