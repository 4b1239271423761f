# Scales on CPU. With the embedded SQLite store the ceiling is one replica (the volume is
# ReadWriteOnce); raise maxReplicas once the shared PostgreSQL/S3 backends are deployed.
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
  minReplicas: 1
  maxReplicas: 1
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 75
