# slipstudy: test drives (video + wheel log) -> tracked motion, slip, fitted RK4 model, reports.
# The data contract is docs/formats.md; this file is only the table of contents.
from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


report: "report/workflow.rst"


include: "rules/common.smk"
include: "rules/measure.smk"
include: "rules/slip.smk"
include: "rules/model.smk"
include: "rules/predict.smk"
include: "rules/report.smk"


rule all:
    default_target: True
    input:
        all_targets(),
