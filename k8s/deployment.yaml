# One replica with the embedded SQLite store on a ReadWriteOnce volume. Jobs left running by a
# restart are re-queued, so Recreate rollouts lose nothing.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: crease
  labels:
    app.kubernetes.io/name: crease
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: crease
  template:
    metadata:
      labels:
        app.kubernetes.io/name: crease
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: "/metrics"
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: crease
          image: crease:latest
          imagePullPolicy: IfNotPresent
          args: ["serve"]
          ports:
            - name: http
              containerPort: 8080
          envFrom:
            - configMapRef:
                name: crease
          env:
            - name: CREASE_TOKENS
              valueFrom:
                secretKeyRef:
                  name: crease-tokens
                  key: tokens
                  optional: true
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              memory: 8Gi
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            failureThreshold: 3
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            failureThreshold: 2
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
          volumeMounts:
            - name: data
              mountPath: /var/lib/crease
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: crease-data
