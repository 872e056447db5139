apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: grasp-service
spec:
  minAvailable: 1
  selector:
    matchLabels: {app.kubernetes.io/name: grasp-service}
