# kubectl apply -k deploy/k8s    (kustomize: every manifest of the deployment)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: scgrasp
resources:
  - namespace.yaml
  - executor.yaml
  - segment.yaml
  - grasp.yaml
  - complete-apple.yaml
  - complete-bottle.yaml
  - complete-bowl.yaml
  - complete-box.yaml
  - complete-can.yaml
  - complete-hammer.yaml
  - orchestrator.yaml
images:
  - name: scgrasp   # point at your registry: kustomize edit set image scgrasp=REGISTRY/scgrasp:TAG
    newTag: latest
