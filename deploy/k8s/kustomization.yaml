# The cluster deployment: kubectl apply -k deploy/k8s (kustomize v4.1+ / kubectl 1.22+; CI renders
# it with kubectl 1.37's kustomize v5.8 under the default load restrictions).
# Before the first apply (deploy/README.md):
#   1. push the image to the cluster's registry and name it under `images:` below;
#   2. create the auth token file `auth-token` beside this file (it is never committed):
#        head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' > deploy/k8s/auth-token
#      Without it kustomize stops with "...deploy/k8s/auth-token: no such file or directory".
# The number of replay shards is set in one place, `spec.replicas` of the replay StatefulSet
# (replay.yaml); the replacements below carry it to the learner and the actors.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: buoy
resources:
  - namespace.yaml
  - replay.yaml
  - learner.yaml
  - actors.yaml
  # The ConfigMap buoy-config, generated from deploy/config/buoy.toml by that folder's own
  # kustomization (the file every deployment reads).
  - ../config
secretGenerator:
  - name: buoy-auth
    files:
      - token=auth-token
images:
  - name: buoy
    newName: registry.example.com/buoy
    newTag: "0.1.0"
replacements:
  - source:
      kind: StatefulSet
      name: replay
      fieldPath: spec.replicas
    targets:
      - select:
          kind: StatefulSet
          name: learner
        fieldPaths:
          - spec.template.spec.containers.[name=learner].env.[name=REPLAY_SHARDS].value
      - select:
          kind: Deployment
          name: actor
        fieldPaths:
          - spec.template.spec.containers.[name=actor].env.[name=REPLAY_SHARDS].value
