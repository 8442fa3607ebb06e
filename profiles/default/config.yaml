# Workflow profile: picked up automatically by `snakemake` (Snakemake >= 8), so no flags are needed.
cores: all
keep-going: true
printshellcmds: false
show-failed-logs: true
rerun-incomplete: true
rerun-triggers: [mtime, params, input, code]
latency-wait: 10
default-resources:
  mem_mb: 1000
  runtime: 10
