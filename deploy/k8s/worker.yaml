# Workers: `replicas` is the knob for scale (kubectl -n skate scale deploy/worker --replicas=32).
# Each trains one design at a time with --threads cores. On SIGTERM a worker hands its lease
# back to the coordinator (the trial goes back to the queue at once instead of waiting for the
# lease to expire); the grace period gives it the time to say so.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: worker
  namespace: skate
  labels:
    app.kubernetes.io/name: skate-worker
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: skate-worker
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 25%
      maxSurge: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: skate-worker
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      terminationGracePeriodSeconds: 60
      containers:
        - name: worker
          image: skate:local
          imagePullPolicy: IfNotPresent
          command: ["/usr/local/bin/worker"]
          args: ["--url", "http://coordinator:8080", "--threads", "2", "--work-dir", "/scratch"]
          env:
            - name: SKATE_WORKER_TOKEN
              valueFrom:
                secretKeyRef:
                  name: skate-tokens
                  key: SKATE_WORKER_TOKEN
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
          volumeMounts:
            - name: scratch
              mountPath: /scratch
      volumes:
        - name: scratch
          emptyDir:
            sizeLimit: 5Gi
