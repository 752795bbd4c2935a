# Joins the shards of deploy/kubernetes/sweep-job.yaml into /results/merged once that Job is complete (see
# there). It refuses a shard given twice and names a missing one; it exits 1 when the plan's criteria fail.
apiVersion: batch/v1
kind: Job
metadata:
  name: hil-sweep-merge
spec:
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: hil-bench:latest
          command:
            - sh
            - -c
            - exec hil-gcs sweep merge /results/shard-0 /results/shard-1 /results/shard-2 /results/shard-3
              --out /results/merged
          resources:
            requests: { cpu: "1", memory: 256Mi }
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim: { claimName: hil-sweep-results }
