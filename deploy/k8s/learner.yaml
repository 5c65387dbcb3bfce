# The learner: one pod, a volume for its run folder and checkpoints; it resumes from them
# after a restart (--auto-resume) and samples from every replay shard (REPLAY_SHARDS, set by
# kustomization.yaml from the replay StatefulSet's replicas).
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
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      terminationGracePeriodSeconds: 60
      containers:
        - name: learner
          image: buoy
          imagePullPolicy: IfNotPresent
          command: ["/bin/sh", "-c"]
          args:
            - >-
              case "$REPLAY_SHARDS" in ''|*[!0-9]*|0)
              echo "REPLAY_SHARDS is '$REPLAY_SHARDS': apply with kubectl apply -k deploy/k8s" >&2;
              exit 64;; esac;
              k=0; while [ "$k" -lt "$REPLAY_SHARDS" ]; do
              set -- "$@" --replay "http://replay-$k.replay:50051"; k=$((k + 1)); done;
              exec buoy learner --listen 0.0.0.0:50061 --metrics-listen 0.0.0.0:9101
              --run-dir /data/runs/learner --auto-resume --auth-token-file /auth/token "$@"
          env:
            - {name: BUOY_CONFIG, value: /config/buoy.toml}
            - {name: REPLAY_SHARDS, value: "set by kustomization.yaml"}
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
          requests: {storage: 10Gi}
