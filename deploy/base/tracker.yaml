apiVersion: apps/v1
kind: Deployment
metadata:
  name: tracker
  labels: { app.kubernetes.io/name: tracker }
spec:
  # trackers share the workers by rendezvous hashing over their liveliness tokens; a dead
  # tracker's workers continue on the others within about 3 s
  replicas: 2
  selector:
    matchLabels: { app.kubernetes.io/name: tracker }
  template:
    metadata:
      labels: { app.kubernetes.io/name: tracker }
    spec:
      automountServiceAccountToken: false
      terminationGracePeriodSeconds: 20
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile: { type: RuntimeDefault }
      affinity:
        podAntiAffinity:
          preferredDuringSchedulingIgnoredDuringExecution:
            - weight: 100
              podAffinityTerm:
                topologyKey: kubernetes.io/hostname
                labelSelector:
                  matchLabels: { app.kubernetes.io/name: tracker }
      containers:
        - name: tracker
          image: aislesight
          args: ["tracker", "--instance", "$(POD_NAME)"]
          env:
            - name: POD_NAME
              valueFrom: { fieldRef: { fieldPath: metadata.name } }
            - { name: AISLESIGHT_ZENOH_CONNECT, value: "tcp/zenoh-router:7447" }
            - { name: ZENOH_CONFIG, value: /etc/aislesight/zenoh/client.json5 }
          resources:
            requests: { cpu: "1", memory: 512Mi }
            limits: { cpu: "2", memory: 1Gi }
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: { drop: ["ALL"] }
          volumeMounts:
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
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: tracker
spec:
  minAvailable: 1
  selector:
    matchLabels: { app.kubernetes.io/name: tracker }
