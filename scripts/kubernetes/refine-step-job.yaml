# One ask/tell refinement step as a Kubernetes Indexed Job (not tested here; see
# docs/cluster.md). A driver (a CronJob, Argo, or a loop on a workstation) repeats:
#   latticedb refine /work/db.ldb --ask --out /work/ask.jsonl $OPTIONS --json   # status "asked"?
#   kubectl apply -f refine-step-job.yaml && kubectl wait --for=condition=complete job/latticedb-step
#   latticedb refine /work/db.ldb --tell <(cat /work/step-*.jsonl) $OPTIONS
#   kubectl delete job latticedb-step
# until the ask's status is "converged" or "budget spent". OPTIONS (--max-simulations,
# --sigma, ...) must be the same for every ask and tell.
apiVersion: batch/v1
kind: Job
metadata:
  name: latticedb-step
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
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
              latticedb simulate --plan /work/ask.jsonl
              --shard "${JOB_COMPLETION_INDEX}/16"
              --out "/work/step-${JOB_COMPLETION_INDEX}.jsonl"
          resources:
            requests: {cpu: "1", memory: 512Mi}
          volumeMounts:
            - {name: work, mountPath: /work}
      volumes:
        - name: work
          persistentVolumeClaim: {claimName: latticedb-work}
