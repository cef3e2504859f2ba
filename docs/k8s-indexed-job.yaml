# One starplate batch job as a Kubernetes Indexed Job: pod k renders shard k of 16
# (frames k, k+16, ...). The output volume is shared by all pods; a pod that fails is retried
# with --resume and skips the frames whose files verify. Afterwards, in any pod or machine with
# the volume: starplate batch merge /out --frames 10000
apiVersion: batch/v1
kind: Job
metadata:
  name: starplate-batch
spec:
  completions: 16
  parallelism: 16
  completionMode: Indexed
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: starplate
          image: starplate:latest        # an image with the binary and Mesa's lavapipe or a GPU driver
          command: ["sh", "-c"]
          args:
            - exec starplate batch /job/job.toml --out /out --shard "$JOB_COMPLETION_INDEX/16" --resume
          volumeMounts:
            - { name: job, mountPath: /job }
            - { name: out, mountPath: /out }
      volumes:
        - name: job
          configMap: { name: starplate-job }
        - name: out
          persistentVolumeClaim: { claimName: starplate-out }
