# The learner: one pod, a volume for its run folder and checkpoints; it resumes from them
# after a restart (--auto-resume) and samples from every replay shard.
apiVersion: v1
kind: Service
metadata:
  name: learner
  labels: {app: buoy-learner}
spec:
  selector: {app: buoy-learner}
  ports:
    - {name: grpc, port: 50061}
    - {name: metrics, port: 9101}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: learner
spec:
  serviceName: learner
  replicas: 1
  selector:
    matchLabels: {app: buoy-learner}
  template:
    metadata:
      labels: {app: buoy-learner}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9101"
    spec:
      securityContext: {runAsNonRoot: true, runAsUser: 10001, fsGroup: 10001}
      terminationGracePeriodSeconds: 60
      containers:
        - name: learner
          image: buoy
          args: ["learner", "--listen", "0.0.0.0:50061", "--metrics-listen", "0.0.0.0:9101",
                 "--run-dir", "/data/runs/learner", "--auto-resume",
                 "--replay", "http://replay-0.replay:50051",
                 "--replay", "http://replay-1.replay:50051",
                 "--auth-token-file", "/auth/token"]
          env:
            - {name: BUOY_CONFIG, value: /config/buoy.toml}
          ports:
            - {name: grpc, containerPort: 50061}
            - {name: metrics, containerPort: 9101}
          readinessProbe:
            grpc: {port: 50061}
            periodSeconds: 5
          livenessProbe:
            grpc: {port: 50061}
            initialDelaySeconds: 10
            periodSeconds: 10
          resources:
            requests: {cpu: "2", memory: 1Gi}
            limits: {memory: 2Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: config, mountPath: /config, readOnly: true}
            - {name: auth, mountPath: /auth, readOnly: true}
      volumes:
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
          requests: {storage: 10Gi}
