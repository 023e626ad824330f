# KubeRay RayJob for penalty-league: creates a Ray cluster (1 head + N CPU worker pods), runs the league
# driver `python -m league.run --config configs/default.yaml` on it, and tears the cluster down afterwards.
#
#   kubectl apply -f configs/cluster/rayjob.yaml        # needs the KubeRay operator (ray.io/v1 CRDs)
#   kubectl get rayjob penalty-league                   # JOB STATUS / DEPLOYMENT STATUS
#   kubectl logs -f job/penalty-league                  # the submitter pod follows the driver's output
#
# The image must contain the repository with its venv; build it from the repository root, e.g.
#
#   FROM rayproject/ray:2.60.1-py311-cpu                # same Ray and Python as constraints.txt
#   USER root
#   RUN apt-get update && apt-get install -y --no-install-recommends make libegl1 libgl1-mesa-dri \
#       && rm -rf /var/lib/apt/lists/*
#   USER ray
#   COPY --chown=ray:users . /home/ray/penalty-league
#   WORKDIR /home/ray/penalty-league
#   RUN make setup                                      # .venv with the pinned versions
#   ENV PATH=/home/ray/penalty-league/.venv/bin:$PATH   # KubeRay's `ray start` and the driver use the venv
#
# EDIT before use:
#   - image (all three places): your registry/tag of the image above.
#   - workerGroupSpecs[0].replicas/minReplicas/maxReplicas: N worker pods; their CPU requests/limits.
#   - entrypoint overrides: workers.num_workers (about N x worker CPUs / workers.cpus_per_worker), e.g.
#     `workers.num_workers=30`, and any other dotted config overrides.
#   - the `runs` volume: a PersistentVolumeClaim (here `penalty-league-runs`, created beforehand) so that the
#     run directory (metrics, checkpoints, pool, recordings, figures) outlives the pods.
#   - the driver connects through workers.ray_address=auto (the default); KubeRay sets RAY_ADDRESS.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: penalty-league
  labels:
    app.kubernetes.io/name: penalty-league
spec:
  # Runs in the head pod through a shell; the repository (and configs/) lives in the image's WORKDIR.
  entrypoint: cd /home/ray/penalty-league && python -m league.run --config configs/default.yaml
  runtimeEnvYAML: |
    env_vars:
      MUJOCO_GL: egl
      WANDB_MODE: offline
  submissionMode: K8sJobMode
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 3600       # keep the finished cluster this long for inspection
  activeDeadlineSeconds: 172800       # EDIT: hard wall-clock limit of the whole job (s)
  backoffLimit: 0                     # EDIT: retries of a failed job (each retry is a fresh submission)
  rayClusterSpec:
    rayVersion: "2.60.1"              # must match constraints.txt
    enableInTreeAutoscaling: false
    headGroupSpec:
      rayStartParams:
        dashboard-host: "0.0.0.0"
      template:
        spec:
          containers:
            - name: ray-head
              image: ghcr.io/YOUR_ORG/penalty-league:latest    # EDIT
              imagePullPolicy: IfNotPresent
              ports:
                - containerPort: 6379
                  name: gcs-server
                - containerPort: 8265
                  name: dashboard
                - containerPort: 10001
                  name: client
              resources:              # the head runs the driver and both PPO learners
                requests:
                  cpu: "4"
                  memory: 16Gi
                limits:
                  cpu: "4"
                  memory: 16Gi
              volumeMounts:
                - name: runs
                  mountPath: /home/ray/penalty-league/runs
          volumes:
            - name: runs
              persistentVolumeClaim:
                claimName: penalty-league-runs                 # EDIT
    workerGroupSpecs:
      - groupName: cpu-workers
        replicas: 4                   # EDIT: N worker pods
        minReplicas: 4
        maxReplicas: 4
        rayStartParams: {}
        template:
          spec:
            containers:
              - name: ray-worker
                image: ghcr.io/YOUR_ORG/penalty-league:latest  # EDIT
                imagePullPolicy: IfNotPresent
                resources:            # rollout workers: one PenaltyEnv process per Ray CPU by default
                  requests:
                    cpu: "8"
                    memory: 16Gi
                  limits:
                    cpu: "8"
                    memory: 16Gi
  submitterPodTemplate:
    spec:
      restartPolicy: Never
      containers:
        - name: ray-job-submitter
          image: ghcr.io/YOUR_ORG/penalty-league:latest        # EDIT
          resources:
            requests:
              cpu: 200m
              memory: 256Mi
