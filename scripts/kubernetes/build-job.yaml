# A sharded build as a Kubernetes Indexed Job (not tested here; see docs/cluster.md).
# Prerequisites: an image with the latticedb binary (and your simulator), and a ReadWriteMany
# volume `latticedb-work` that holds plan.jsonl (written by `latticedb plan ... --out
# /work/plan.jsonl` beforehand). Each of the 64 pods simulates the points with
# id % 64 == JOB_COMPLETION_INDEX; import the concatenated outcomes when the Job has completed:
#   kubectl wait --for=condition=complete job/latticedb-simulate --timeout=24h
#   latticedb import --plan /work/plan.jsonl --outcomes <(cat /work/outcomes-*.jsonl) --out db.ldb
apiVersion: batch/v1
kind: Job
metadata:
  name: latticedb-simulate
spec:
  completionMode: Indexed
  completions: 64
  parallelism: 64
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: simulate
          image: registry.example.com/latticedb:latest
          command: ["sh", "-c"]
          args:
            - >-
              latticedb simulate --plan /work/plan.jsonl
              --shard "${JOB_COMPLETION_INDEX}/64"
              --out "/work/outcomes-${JOB_COMPLETION_INDEX}.jsonl"
          resources:
            requests: {cpu: "1", memory: 512Mi}
          volumeMounts:
            - {name: work, mountPath: /work}
      volumes:
        - name: work
          persistentVolumeClaim: {claimName: latticedb-work}
