# Creates the study once (a no-op when it exists). Change the config path for another study
# from the image's /etc/skate/configs (e.g. paper/study-1d-base.toml).
apiVersion: batch/v1
kind: Job
metadata:
  name: create-study
  namespace: skate
spec:
  backoffLimit: 20
  template:
    spec:
      restartPolicy: OnFailure
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: create
          image: skate:local
          imagePullPolicy: IfNotPresent
          args: ["create", "/etc/skate/configs/study-quick.toml", "--if-absent",
                 "--url", "http://coordinator:8080"]
          env:
            - name: SKATE_ADMIN_TOKEN
              valueFrom:
                secretKeyRef:
                  name: skate-tokens
                  key: SKATE_ADMIN_TOKEN
