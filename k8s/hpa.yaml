# Scales on CPU. With the embedded SQLite store the ceiling is one replica (the volume is
# ReadWriteOnce); k8s/scaled/ is the set-up for many replicas on PostgreSQL and S3.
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
