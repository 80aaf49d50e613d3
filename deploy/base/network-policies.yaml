# Nothing reaches an aislesight pod unless allowed below.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: default-deny-ingress
spec:
  podSelector: {}
  policyTypes: ["Ingress"]
---
# the router takes zenoh sessions from the services and from the site's fleet software (pose
# sources, readers) in the namespaces labelled aislesight.io/zenoh-client: "true"
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: zenoh-router
spec:
  podSelector:
    matchLabels: { app.kubernetes.io/name: zenoh-router }
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels: { app.kubernetes.io/part-of: aislesight }
        - namespaceSelector:
            matchLabels: { aislesight.io/zenoh-client: "true" }
      ports:
        - { port: 7447, protocol: TCP }
---
# the gateway's HTTP API and dashboard, from anywhere
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: gateway
spec:
  podSelector:
    matchLabels: { app.kubernetes.io/name: gateway }
  policyTypes: ["Ingress"]
  ingress:
    - ports:
        - { port: 8000, protocol: TCP }
