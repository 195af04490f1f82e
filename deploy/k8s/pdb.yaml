# A node drain takes at most one replica at a time.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: ccrd
  namespace: ccr
spec:
  maxUnavailable: 1
  selector:
    matchLabels: {app.kubernetes.io/name: ccrd}
