# SLURM profile: `snakemake --profile profiles/slurm` (the workflow profile profiles/default still
# applies underneath). Fill in your cluster's account and partition below (or pass them with
# `--default-resources slurm_account=... slurm_partition=...`); everything else works as it is.
executor: slurm
jobs: 50                      # SLURM jobs in the queue at once
latency-wait: 60              # a shared file system may show a job's outputs late
default-resources:
  slurm_account: "FILL-IN-YOUR-ACCOUNT"
  slurm_partition: "FILL-IN-YOUR-PARTITION"
  mem_mb: 1000
  runtime: 10
# One submission per drive: every per-drive stage joins the group `drive`; a drive's jobs form one
# connected part of the job graph, so Snakemake submits each drive as one group job (the stages still
# run as their own rules inside it, with their own logs and benchmarks). The study-level work (the
# joint fits per robot/surface, each drive's leave-one-out prediction from its peers, the summary)
# needs every drive and is one more submission, group `study`. Raise drive's group-components to pack
# several drives per submission.
groups:
  - track=drive
  - measured=drive
  - commanded=drive
  - kinematic=drive
  - sync=drive
  - trajectory=drive
  - tracker_comparison=drive
  - slip=drive
  - fit=drive
  - simulate=drive
  - compare=drive
  - validate=drive
  - plots=drive
  - drive_report=drive
  - recording=drive
  - surfaces=study
  - predict=study
  - study=study
group-components:
  - drive=1
  - study=100000
