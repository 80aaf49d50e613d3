# every service: the site's TLS files, its own zenoh client file (role and password)
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: policy-cache
spec:
  template:
    spec:
      containers:
        - name: policy-cache
          env:
            - { name: AISLESIGHT_ZENOH_CONNECT, value: "tls/zenoh-router:7447" }
            - { name: ZENOH_CONFIG, value: /etc/aislesight/zenoh-client/client.json5 }
          volumeMounts:
            - { name: tls, mountPath: /etc/aislesight/tls, readOnly: true }
            - { name: zenoh-client, mountPath: /etc/aislesight/zenoh-client, readOnly: true }
      volumes:
        - name: tls
          secret: { secretName: zenoh-tls }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: tracker
spec:
  template:
    spec:
      containers:
        - name: tracker
          env:
            - { name: AISLESIGHT_ZENOH_CONNECT, value: "tls/zenoh-router:7447" }
            - { name: ZENOH_CONFIG, value: /etc/aislesight/zenoh-client/client.json5 }
          volumeMounts:
            - { name: tls, mountPath: /etc/aislesight/tls, readOnly: true }
            - { name: zenoh-client, mountPath: /etc/aislesight/zenoh-client, readOnly: true }
      volumes:
        - name: tls
          secret: { secretName: zenoh-tls }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: gateway
spec:
  template:
    spec:
      containers:
        - name: gateway
          env:
            - { name: AISLESIGHT_ZENOH_CONNECT, value: "tls/zenoh-router:7447" }
            - { name: ZENOH_CONFIG, value: /etc/aislesight/zenoh-client/client.json5 }
          volumeMounts:
            - { name: tls, mountPath: /etc/aislesight/tls, readOnly: true }
            - { name: zenoh-client, mountPath: /etc/aislesight/zenoh-client, readOnly: true }
      volumes:
        - name: tls
          secret: { secretName: zenoh-tls }
