# Allows voluntary evictions of the single replica: a restart re-queues its running jobs.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: crease
  labels:
    app.kubernetes.io/name: crease
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: crease
