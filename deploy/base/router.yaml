apiVersion: v1
kind: Service
metadata:
  name: zenoh-router
  labels: { app.kubernetes.io/name: zenoh-router }
spec:
  selector: { app.kubernetes.io/name: zenoh-router }
  ports:
    - { name: zenoh, port: 7447, targetPort: zenoh, protocol: TCP }
---
# one stable name per router (zenoh-router-0.zenoh-router-mesh, ...) so that routers can mesh
apiVersion: v1
kind: Service
metadata:
  name: zenoh-router-mesh
  labels: { app.kubernetes.io/name: zenoh-router }
spec:
  clusterIP: None
  publishNotReadyAddresses: true
  selector: { app.kubernetes.io/name: zenoh-router }
  ports:
    - { name: zenoh, port: 7447, targetPort: zenoh, protocol: TCP }
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: zenoh-router
  labels: { app.kubernetes.io/name: zenoh-router }
spec:
  serviceName: zenoh-router-mesh
  replicas: 1
  selector:
    matchLabels: { app.kubernetes.io/name: zenoh-router }
  template:
    metadata:
      labels: { app.kubernetes.io/name: zenoh-router }
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile: { type: RuntimeDefault }
      containers:
        - name: zenohd
          # the version of the eclipse-zenoh package aislesight depends on
          image: eclipse/zenoh:1.10.2
          args: ["-c", "/etc/zenoh/router.json5"]
          ports:
            - { name: zenoh, containerPort: 7447, protocol: TCP }
          readinessProbe:
            tcpSocket: { port: zenoh }
            periodSeconds: 5
          livenessProbe:
            tcpSocket: { port: zenoh }
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests: { cpu: 250m, memory: 128Mi }
            limits: { cpu: "2", memory: 512Mi }
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: { drop: ["ALL"] }
          volumeMounts:
            - { name: zenoh-config, mountPath: /etc/zenoh, readOnly: true }
      volumes:
        - name: zenoh-config
          configMap: { name: zenoh-config }
