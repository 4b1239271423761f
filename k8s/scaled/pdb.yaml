# Keeps two replicas serving during voluntary disruptions; an evicted replica hands its
# running jobs back to the queue.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: crease
  labels:
    app.kubernetes.io/name: crease
spec:
  minAvailable: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: crease
