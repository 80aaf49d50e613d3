apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: policy-cache
  labels: { app.kubernetes.io/name: policy-cache }
spec:
  serviceName: policy-cache
  replicas: 1
  selector:
    matchLabels: { app.kubernetes.io/name: policy-cache }
  template:
    metadata:
      labels: { app.kubernetes.io/name: policy-cache }
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: { type: RuntimeDefault }
      containers:
        - name: policy-cache
          image: aislesight
          args: ["policy-cache", "--instance", "$(POD_NAME)",
                 "--layout", "/usr/share/aislesight/layouts/paper.json"]
          env:
            - name: POD_NAME
              valueFrom: { fieldRef: { fieldPath: metadata.name } }
            - { name: AISLESIGHT_ZENOH_CONNECT, value: "tcp/zenoh-router:7447" }
            - { name: ZENOH_CONFIG, value: /etc/aislesight/zenoh/client.json5 }
          resources:
            requests: { cpu: 500m, memory: 512Mi }
            limits: { cpu: "2", memory: 2Gi }
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: { drop: ["ALL"] }
          volumeMounts:
            - { name: policies, mountPath: /var/lib/aislesight/policies }
            - { name: numba-cache, mountPath: /var/cache/aislesight }
            - { name: tmp, mountPath: /tmp }
            - { name: zenoh-config, mountPath: /etc/aislesight/zenoh, readOnly: true }
      volumes:
        - name: numba-cache
          emptyDir: {}
        - name: tmp
          emptyDir: {}
        - name: zenoh-config
          configMap: { name: zenoh-config }
  volumeClaimTemplates:
    - metadata:
        name: policies
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests: { storage: 1Gi }
