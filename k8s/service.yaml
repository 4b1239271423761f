apiVersion: v1
kind: Service
metadata:
  name: crease
  labels:
    app.kubernetes.io/name: crease
  annotations:
    prometheus.io/scrape: "true"
    prometheus.io/port: "8080"
spec:
  selector:
    app.kubernetes.io/name: crease
  ports:
    - name: http
      port: 80
      targetPort: http
