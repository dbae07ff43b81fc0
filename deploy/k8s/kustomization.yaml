# kubectl apply -k deploy/k8s        (after creating the secret, see secret.example.yaml)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: skate
resources:
  - namespace.yaml
  - coordinator.yaml
  - worker.yaml
  - study-job.yaml
