# Loads every dashboard JSON of /var/lib/grafana/dashboards (deploy/grafana/dashboards) at start.
apiVersion: 1
providers:
  - name: scfl
    folder: SCFL
    type: file
    disableDeletion: true
    allowUiUpdates: false
    options:
      path: /var/lib/grafana/dashboards
      foldersFromFilesStructure: false
