# The coordinator: one replica (SQLite has one writer), its database and artifacts on a
# persistent volume, reachable in the cluster as http://coordinator.skate:8080.
apiVersion: v1
kind: Service
metadata:
  name: coordinator
  namespace: skate
  labels:
    app.kubernetes.io/name: skate-coordinator
spec:
  selector:
    app.kubernetes.io/name: skate-coordinator
  ports:
    - name: http
      port: 8080
      targetPort: http
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: coordinator
  namespace: skate
  labels:
    app.kubernetes.io/name: skate-coordinator
spec:
  serviceName: coordinator
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: skate-coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: skate-coordinator
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      terminationGracePeriodSeconds: 30
      containers:
        - name: coordinator
          image: skate:local
          imagePullPolicy: IfNotPresent
          args: ["serve", "--db", "/data/coordinator.db", "--bind", "0.0.0.0:8080"]
          envFrom:
            - secretRef:
                name: skate-tokens
          ports:
            - name: http
              containerPort: 8080
          readinessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 5
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests:
              cpu: 500m
              memory: 256Mi
            limits:
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
          volumeMounts:
            - name: data
              mountPath: /data
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 20Gi
