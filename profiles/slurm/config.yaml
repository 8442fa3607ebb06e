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
# Four kinds of submission, in the order the job graph needs them:
# - `drive`: a drive's measurement, slip and paper-model fit (one group job per drive; the stages still
#   run as their own rules inside it, with their own logs and benchmarks);
# - `study`: the joint fit of each robot/surface (`surface_fit`, one rule job each, joined by
#   `surfaces`), the prediction folds' fits and each drive's prediction from its peers (needs every
#   drive's `drive` job), one submission, whose cores Snakemake sums over the rule jobs that can run
#   side by side (the robot/surfaces' fits run in parallel inside it);
# - `report`: a drive's figures, page and recording (they show the prediction, so they follow `study`),
#   one group job per drive;
# - `summary`: the study page over every drive's report, one submission.
# A group must not depend on itself through another group, which is why the reports are not in
# `drive`. Raise the group-components of `drive` or `report` to pack several drives per submission.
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
  - surface_fit=study
  - surfaces=study
  - fold_fit=study
  - predict=study
  - plots=report
  - drive_report=report
  - recording=report
  - study=summary
group-components:
  - drive=1
  - study=100000
  - report=1
  - summary=100000
