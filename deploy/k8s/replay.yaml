# Replay shards: one pod per shard with its own volume for checkpoints. Pod k is reachable as
# replay-k.replay:50051 through the headless service. `spec.replicas` is the shard count, the
# one place it is set: kustomization.yaml carries it to the learner and the actors.
apiVersion: v1
kind: Service
metadata:
  name: replay
  labels: {app: buoy-replay}
spec:
  clusterIP: None
  selector: {app: buoy-replay}
  ports:
    - {name: grpc, port: 50051}
    - {name: metrics, port: 9100}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: replay
spec:
  serviceName: replay
  replicas: 2
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app: buoy-replay}
  template:
    metadata:
      labels: {app: buoy-replay}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9100"
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      terminationGracePeriodSeconds: 60
      containers:
        - name: replay
          image: buoy
          imagePullPolicy: IfNotPresent
          args: ["replay", "--listen", "0.0.0.0:50051", "--metrics-listen", "0.0.0.0:9100",
                 "--checkpoint-dir", "/data/replay", "--restore-if-present",
                 "--auth-token-file", "/auth/token"]
          env:
            - {name: BUOY_CONFIG, value: /config/buoy.toml}
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: metrics, containerPort: 9100}
          readinessProbe:
            grpc: {port: 50051}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50051}
            initialDelaySeconds: 10
            periodSeconds: 10
          resources:
            requests: {cpu: "1", memory: 2Gi}
            limits: {memory: 4Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: tmp, mountPath: /tmp}
            - {name: config, mountPath: /config, readOnly: true}
            - {name: auth, mountPath: /auth, readOnly: true}
      volumes:
        - name: tmp
          emptyDir: {}
        - name: config
          configMap: {name: buoy-config}
        - name: auth
          secret: {secretName: buoy-auth}
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests: {storage: 20Gi}
