apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: crease-data
  labels:
    app.kubernetes.io/name: crease
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 50Gi
