# The backends' URLs and credentials. Replace the values (or create the Secret from your
# secret manager) before applying; the password never appears in crease's logs or errors.
apiVersion: v1
kind: Secret
metadata:
  name: crease-backends
  labels:
    app.kubernetes.io/name: crease
type: Opaque
stringData:
  CREASE_STORE: "postgres://crease:CHANGE-ME@postgres.crease.svc:5432/crease"
  CREASE_BLOBS: "s3://crease-farm/jobs"
  AWS_REGION: "us-east-1"
  AWS_ACCESS_KEY_ID: "CHANGE-ME"
  AWS_SECRET_ACCESS_KEY: "CHANGE-ME"
  # For an S3-compatible server other than AWS:
  # AWS_ENDPOINT: "http://minio.crease.svc:9000"
  # AWS_ALLOW_HTTP: "true"
