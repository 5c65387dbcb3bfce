# kubectl apply -k deploy/k8s
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: buoy
resources:
  - namespace.yaml
  - replay.yaml
  - learner.yaml
  - actors.yaml
configMapGenerator:
  - name: buoy-config
    files:
      - buoy.toml=../config/buoy.toml
secretGenerator:
  - name: buoy-auth
    files:
      - token=auth-token.example
images:
  - name: buoy
    newName: buoy
    newTag: latest
