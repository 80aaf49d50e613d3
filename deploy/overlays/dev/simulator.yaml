apiVersion: apps/v1
kind: Deployment
metadata:
  name: simulator
  labels: { app.kubernetes.io/name: simulator }
spec:
  replicas: 1
  selector:
    matchLabels: { app.kubernetes.io/name: simulator }
  template:
    metadata:
      labels: { app.kubernetes.io/name: simulator }
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile: { type: RuntimeDefault }
      containers:
        - name: simulator
          image: aislesight
          args: ["simulate", "--layout", "/usr/share/aislesight/layouts/paper.json",
                 "--workers", "10"]
          env:
            - { name: AISLESIGHT_ZENOH_CONNECT, value: "tcp/zenoh-router:7447" }
            - { name: ZENOH_CONFIG, value: /etc/aislesight/zenoh/client.json5 }
          resources:
            requests: { cpu: 100m, memory: 128Mi }
            limits: { cpu: 500m, memory: 256Mi }
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: { drop: ["ALL"] }
          volumeMounts:
            - { name: tmp, mountPath: /tmp }
            - { name: zenoh-config, mountPath: /etc/aislesight/zenoh, readOnly: true }
      volumes:
        - name: tmp
          emptyDir: {}
        - name: zenoh-config
          configMap: { name: zenoh-config }
