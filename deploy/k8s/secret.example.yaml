# The tokens, not applied by kustomization.yaml: create the real secret yourself, e.g.
#   kubectl -n skate create secret generic skate-tokens \
#     --from-literal=SKATE_WORKER_TOKEN=$(openssl rand -hex 24) \
#     --from-literal=SKATE_ADMIN_TOKEN=$(openssl rand -hex 24)
apiVersion: v1
kind: Secret
metadata:
  name: skate-tokens
  namespace: skate
type: Opaque
stringData:
  SKATE_WORKER_TOKEN: change-me-worker-token
  SKATE_ADMIN_TOKEN: change-me-admin-token
