apiVersion: v1
kind: Service
metadata:
  name: grasp-service
  labels: {app.kubernetes.io/name: grasp-service}
spec:
  type: ClusterIP
  selector: {app.kubernetes.io/name: grasp-service}
  ports:
    - {name: http, port: 80, targetPort: http}
