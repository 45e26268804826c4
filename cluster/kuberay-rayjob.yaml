# The paper grid as one KubeRay RayJob: KubeRay (v1.5.1 or newer, for authOptions) starts a Ray
# cluster of the project's image, runs `make run SCALE=paper` on its head, and deletes the
# cluster when the job ends.
#
#   docker build -t <registry>/reskill:latest . && docker push <registry>/reskill:latest
#   (set the two image: fields below), then clone the project into the volume once, e.g. with a
#   pod that mounts it: git clone <repo> /mnt/reskill/checkout
#   kubectl apply -f cluster/kuberay-rayjob.yaml
#   kubectl logs -f job/reskill-paper-grid      # the submitter's log: dvc repro's output
#
# RL trials keep their folders in the storage RESKILL_RL_STORAGE names (pipeline/rl/sweep/storage.py):
# here a folder of one ReadWriteMany volume (NFS, CephFS, Filestore, EFS...) that head and
# workers mount; a bucket (s3://..., gs://...) works as well, with the pods' credentials, and
# then only the head needs the volume (for the checkout). The driver gathers every trial from the
# storage into the checkout's outputs (README, "Scales, clusters, parameters"). Token auth: KubeRay creates the cluster's token and sets RAY_AUTH_MODE and
# RAY_AUTH_TOKEN in every container. Checked for its structure by tests/test_cluster_files.py;
# the CRD's own schema is not available offline.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: reskill-share
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 200Gi
---
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: reskill-paper-grid
spec:
  entrypoint: >-
    bash -c 'cd /mnt/reskill/checkout
    && (test -e .venv || ln -s /opt/reskill/.venv .venv)
    && RESKILL_RL_STORAGE=/mnt/reskill/storage make run SCALE=paper'
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 600
  rayClusterSpec:
    authOptions:
      mode: token
    headGroupSpec:
      rayStartParams:
        include-dashboard: "false"
        num-cpus: "0"              # the head drives the sweep; the trials run on the workers
      template:
        spec:
          containers:
            - name: ray-head
              image: reskill:latest
              env:
                - name: RAY_ADDRESS
                  value: auto
                - name: MLFLOW_TRACKING_URI
                  value: sqlite:////mnt/reskill/checkout/mlflow.db
              resources:
                requests: {cpu: "4", memory: 16Gi}
                limits: {cpu: "4", memory: 16Gi}
              volumeMounts:
                - {name: share, mountPath: /mnt/reskill}
          volumes:
            - name: share
              persistentVolumeClaim: {claimName: reskill-share}
    workerGroupSpecs:
      - groupName: cpu
        replicas: 4
        minReplicas: 4
        maxReplicas: 4
        rayStartParams: {}
        template:
          spec:
            containers:
              - name: ray-worker
                image: reskill:latest
                resources:
                  requests: {cpu: "32", memory: 128Gi}
                  limits: {cpu: "32", memory: 128Gi}
                volumeMounts:
                  - {name: share, mountPath: /mnt/reskill}
            volumes:
              - name: share
                persistentVolumeClaim: {claimName: reskill-share}
