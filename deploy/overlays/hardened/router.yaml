apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: zenoh-router
spec:
  replicas: 3
  template:
    spec:
      containers:
        - name: zenohd
          # each router connects to every router of the mesh (a router ignores itself)
          args: ["-c", "/etc/zenoh/router-hardened.json5",
                 "--connect", "tls/zenoh-router-0.zenoh-router-mesh:7447",
                 "--connect", "tls/zenoh-router-1.zenoh-router-mesh:7447",
                 "--connect", "tls/zenoh-router-2.zenoh-router-mesh:7447"]
          volumeMounts:
            - { name: tls, mountPath: /etc/aislesight/tls, readOnly: true }
            - { name: users, mountPath: /etc/aislesight/secrets, readOnly: true }
      volumes:
        - name: tls
          secret: { secretName: zenoh-tls, defaultMode: 0400 }
        - name: users
          secret: { secretName: zenoh-users, defaultMode: 0400 }
