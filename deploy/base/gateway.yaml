apiVersion: v1
kind: Service
metadata:
  name: gateway
  labels: { app.kubernetes.io/name: gateway }
spec:
  selector: { app.kubernetes.io/name: gateway }
  ports:
    - { name: http, port: 8000, targetPort: http, protocol: TCP }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: gateway
  labels: { app.kubernetes.io/name: gateway }
spec:
  replicas: 1
  selector:
    matchLabels: { app.kubernetes.io/name: gateway }
  template:
    metadata:
      labels: { app.kubernetes.io/name: gateway }
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile: { type: RuntimeDefault }
      containers:
        - name: gateway
          image: aislesight
          args: ["gateway", "--instance", "$(POD_NAME)", "--http-host", "0.0.0.0",
                 "--http-port", "8000", "--api-keys-file", "/etc/aislesight/secrets/api-keys"]
          env:
            - name: POD_NAME
              valueFrom: { fieldRef: { fieldPath: metadata.name } }
            - { name: AISLESIGHT_ZENOH_CONNECT, value: "tcp/zenoh-router:7447" }
            - { name: ZENOH_CONFIG, value: /etc/aislesight/zenoh/client.json5 }
          ports:
            - { name: http, containerPort: 8000, protocol: TCP }
          readinessProbe:
            httpGet: { path: /readyz, port: http }
            periodSeconds: 5
          livenessProbe:
            httpGet: { path: /healthz, port: http }
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests: { cpu: 500m, memory: 256Mi }
            limits: { cpu: "2", memory: 1Gi }
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: { drop: ["ALL"] }
          volumeMounts:
            - { name: tmp, mountPath: /tmp }
            - { name: numba-cache, mountPath: /var/cache/aislesight }
            - { name: api-keys, mountPath: /etc/aislesight/secrets, readOnly: true }
            - { name: zenoh-config, mountPath: /etc/aislesight/zenoh, readOnly: true }
      volumes:
        - name: tmp
          emptyDir: {}
        - name: numba-cache
          emptyDir: {}
        - name: api-keys
          secret: { secretName: gateway-api-keys }
        - name: zenoh-config
          configMap: { name: zenoh-config }
