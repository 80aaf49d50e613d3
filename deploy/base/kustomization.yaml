# aislesight on Kubernetes: a zenoh router, the policy cache, two trackers and the gateway.
# Overlays: ../overlays/dev (plus a simulated fleet), ../overlays/hardened (TLS, credentials,
# access control, three meshed routers). kubectl apply -k deploy/overlays/dev
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/part-of: aislesight
resources:
  - ../zenoh
  - router.yaml
  - policy-cache.yaml
  - tracker.yaml
  - gateway.yaml
  - network-policies.yaml
secretGenerator:
  - name: gateway-api-keys
    files:
      - api-keys=gateway-api-keys.txt
images:
  - name: aislesight
    newName: aislesight
    newTag: 0.1.0
