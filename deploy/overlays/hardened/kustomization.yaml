# A production site: three meshed routers with TLS (mutual authentication), user/password
# authentication and the access-control list of deploy/zenoh/router-hardened.json5; every
# service connects over TLS with its own certificate and role.
# Before applying: create the Secret zenoh-tls (ca.pem, router.pem, router-key.pem, client.pem,
# client-key.pem; e.g. with cert-manager, the router's names in docs/deploy.md), and replace
# every password and API key under secrets/ (or generate them: docs/deploy.md).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: aislesight
resources:
  - ../../base
secretGenerator:
  - name: zenoh-users
    files:
      - zenoh-users.txt=secrets/zenoh-users.txt
  - name: zenoh-client-tracker
    files:
      - client.json5=secrets/tracker.json5
  - name: zenoh-client-policy-cache
    files:
      - client.json5=secrets/policy-cache.json5
  - name: zenoh-client-gateway
    files:
      - client.json5=secrets/gateway.json5
  - name: gateway-api-keys
    behavior: replace
    files:
      - api-keys=secrets/gateway-api-keys.txt
patches:
  - path: router.yaml
  - path: services.yaml
  - target: { kind: Deployment, name: gateway }
    patch: |-
      - op: add
        path: /spec/template/spec/volumes/-
        value: { name: zenoh-client, secret: { secretName: zenoh-client-gateway } }
  - target: { kind: Deployment, name: tracker }
    patch: |-
      - op: add
        path: /spec/template/spec/volumes/-
        value: { name: zenoh-client, secret: { secretName: zenoh-client-tracker } }
  - target: { kind: StatefulSet, name: policy-cache }
    patch: |-
      - op: add
        path: /spec/template/spec/volumes/-
        value: { name: zenoh-client, secret: { secretName: zenoh-client-policy-cache } }
