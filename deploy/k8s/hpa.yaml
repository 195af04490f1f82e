# More replicas when the solver threads are busy. New pods are found by
# clients when their channel resolves the name again (on a connection loss).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: ccrd
  namespace: ccr
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: ccrd}
  minReplicas: 3
  maxReplicas: 12
  metrics:
    - type: Resource
      resource:
        name: cpu
        target: {type: Utilization, averageUtilization: 70}
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
