apiVersion: v1
kind: ConfigMap
metadata:
  name: crease
  labels:
    app.kubernetes.io/name: crease
data:
  CREASE_ADDR: "0.0.0.0:8080"
  CREASE_DATA_DIR: "/var/lib/crease"
  CREASE_WORKERS: "2"
  CREASE_QUEUE_CAPACITY: "64"
  CREASE_MAX_UPLOAD_BYTES: "1073741824"
  CREASE_MAX_POINTS: "20000000"
  CREASE_JOB_TIMEOUT: "3600"
  CREASE_RESULT_TTL: "86400"
  RUST_LOG: "info"
