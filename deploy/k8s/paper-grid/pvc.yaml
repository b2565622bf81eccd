# Written by `scfl sweep --emit-k8s` for the sweep folder runs/paper-grid (480 runs).
# kubectl apply -f pvc.yaml -f job.yaml; then scfl report on the claim's folder.
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: scfl-results
  labels:
    app.kubernetes.io/name: scfl
    app.kubernetes.io/component: sweep
    scfl/sweep: paper-grid
spec:
  accessModes:
    - ReadWriteMany
  resources:
    requests:
      storage: 10Gi
