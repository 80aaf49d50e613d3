# A development site: the base plus a simulated fleet of 10 workers.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: aislesight-dev
resources:
  - ../../base
  - simulator.yaml
