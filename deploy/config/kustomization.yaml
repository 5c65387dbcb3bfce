# deploy/config/buoy.toml as the ConfigMap `buoy-config` of the Kubernetes deployment. It is a
# kustomization of its own so that the file stays where compose and the Dockerfile read it:
# deploy/k8s lists this folder under `resources:`, and kustomize (whose default load
# restrictions refuse generator files outside a kustomization's folder) reads it from here.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
configMapGenerator:
  - name: buoy-config
    files:
      - buoy.toml
