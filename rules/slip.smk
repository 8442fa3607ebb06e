# Slip: tracked vs wheel-commanded motion, phase by phase.


rule slip:
    input:
        unpack(uncertainty_inputs),
        trajectory=rules.trajectory.output.trajectory,
        commanded=rules.commanded.output.commanded,
    output:
        slip_csv=out("slip.csv"),
        slip_json=out("slip.json"),
    params:
        p=params_of("slip", "checks"),
        uncertainty=lambda wc, input: optional_args(wc, input, keys=("sync", "track_json")),
    log:
        log_of("slip"),
    benchmark:
        bench_of("slip")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.slip --drive {wildcards.drive} --params {params.p:q} "
        "--trajectory {input.trajectory:q} --commanded {input.commanded:q} "
        "--out-slip-csv {output.slip_csv:q} --out-slip-json {output.slip_json:q} "
        "{params.uncertainty} 2> {log:q}"
