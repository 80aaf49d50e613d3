# The zenoh configurations of this folder as one ConfigMap (mounted at /etc/zenoh by the router
# and at /etc/aislesight/zenoh by the services); deploy/base includes it.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
configMapGenerator:
  - name: zenoh-config
    files:
      - router.json5
      - client.json5
      - router-hardened.json5
generatorOptions:
  labels:
    app.kubernetes.io/part-of: aislesight
