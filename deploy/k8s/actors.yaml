# Actors: stateless; `replicas` is the scale knob. Each pod takes its actor id (and seed) from
# its name's hash and inserts into one shard chosen the same way (REPLAY_SHARDS, set by
# kustomization.yaml from the replay StatefulSet's replicas).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: actor
spec:
  replicas: 2
  selector:
    matchLabels: {app: buoy-actor}
  template:
    metadata:
      labels: {app: buoy-actor}
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      terminationGracePeriodSeconds: 30
      containers:
        - name: actor
          image: buoy
          imagePullPolicy: IfNotPresent
          command: ["/bin/sh", "-c"]
          args:
            - >-
              case "$REPLAY_SHARDS" in ''|*[!0-9]*|0)
              echo "REPLAY_SHARDS is '$REPLAY_SHARDS': apply with kubectl apply -k deploy/k8s" >&2;
              exit 64;; esac;
              id=$(printf '%s' "$POD_NAME" | cksum | cut -d' ' -f1);
              exec buoy actor --actor-id "$id" --seed "$id"
              --replay "http://replay-$((id % REPLAY_SHARDS)).replay:50051"
              --learner http://learner:50061 --auth-token-file /auth/token
          env:
            - {name: BUOY_CONFIG, value: /config/buoy.toml}
            - {name: REPLAY_SHARDS, value: "set by kustomization.yaml"}
            - name: POD_NAME
              valueFrom:
                fieldRef: {fieldPath: metadata.name}
          resources:
            requests: {cpu: "1", memory: 128Mi}
            limits: {memory: 256Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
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
