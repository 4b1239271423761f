# Scales the shared-backend replicas on CPU (the workers are CPU-bound; a queued job raises
# CPU on whichever replica claims it). The queue depth is exported as crease_queue_depth for
# an external-metrics adapter where one is installed.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: crease
  labels:
    app.kubernetes.io/name: crease
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: crease
  minReplicas: 3
  maxReplicas: 12
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 75
