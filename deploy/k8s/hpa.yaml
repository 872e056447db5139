# Scale on CPU: inference is CPU-bound and each pod's CPU is pinned, so utilisation tracks load closely.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: grasp-service
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: grasp-service}
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target: {type: Utilization, averageUtilization: 70}
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 120
