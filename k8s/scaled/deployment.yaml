# Scale-out: N replicas of the same binary on one PostgreSQL and one S3-compatible bucket.
# Each replica serves the API and runs workers. Use it in place of ../deployment.yaml,
# ../hpa.yaml, ../pdb.yaml and ../pvc.yaml (service.yaml and configmap.yaml stay):
#   kubectl apply -f k8s/configmap.yaml -f k8s/service.yaml -f k8s/scaled/
# A replica that stops (rollout, eviction) hands its running jobs back to the queue; one
# that dies loses its jobs' leases after CREASE_LEASE_SECS and another replica runs them.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: crease
  labels:
    app.kubernetes.io/name: crease
spec:
  replicas: 3
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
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
      terminationGracePeriodSeconds: 60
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
            # CREASE_STORE (postgres://...), CREASE_BLOBS (s3://BUCKET/PREFIX) and the AWS_*
            # variables; see secret.example.yaml.
            - secretRef:
                name: crease-backends
          env:
            - name: CREASE_LEASE_SECS
              value: "30"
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
            # Only uploads being decoded and results being written are staged here; jobs
            # live in PostgreSQL and blobs in the bucket.
            - name: staging
              mountPath: /var/lib/crease
      volumes:
        - name: staging
          emptyDir:
            sizeLimit: 20Gi
