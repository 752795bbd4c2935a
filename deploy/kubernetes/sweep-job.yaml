# A sweep as a Kubernetes Indexed Job: pod I of `completions` flies shard I of N (`--shards N` with the
# JOB_COMPLETION_INDEX the Job controller sets in every pod) into /results/shard-I. Keep `--shards` equal to
# `completions`. Then, once the Job is complete, deploy/kubernetes/sweep-merge.yaml joins the shards:
#
#   kubectl apply -f deploy/kubernetes/sweep-job.yaml
#   kubectl wait --for=condition=complete --timeout=24h job/hil-sweep
#   kubectl apply -f deploy/kubernetes/sweep-merge.yaml
#
# The image holds hil-gcs on PATH and the repository's fixtures/ at /bench/fixtures (a plan names its
# airframe relative to itself); the volume claim `hil-sweep-results` is ReadWriteMany so every pod writes
# its shard beside the others'. A pod exits 1 when its shard's criteria fail: with backoffLimitPerIndex 0
# that index is not retried (the runs are deterministic) and the merge judges the whole plan.
apiVersion: batch/v1
kind: Job
metadata:
  name: hil-sweep
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: sweep
          image: hil-bench:latest
          command:
            - sh
            - -c
            - exec hil-gcs sweep /bench/fixtures/sweeps/smoke.toml --shards 4 --jobs 2
              --out "/results/shard-$JOB_COMPLETION_INDEX"
          resources:
            requests: { cpu: "2", memory: 512Mi }
            limits: { cpu: "2", memory: 1Gi }
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim: { claimName: hil-sweep-results }
