apiVersion: v1
kind: Namespace
metadata:
  name: skate
  labels:
    app.kubernetes.io/part-of: skate-codesign
