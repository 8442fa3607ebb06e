# The paper's model: effective-torque fit, RK4 simulation, comparison with the tracked motion.


rule fit:
    input:
        trajectory=rules.trajectory.output.trajectory,
        commanded=rules.commanded.output.commanded,
        slip_csv=rules.slip.output.slip_csv,
        checks=checks_inputs,
    output:
        fit=out("fit.json"),
    params:
        p=params_of("fit", "model", robot=True),
    log:
        log_of("fit"),
    benchmark:
        bench_of("fit")
    priority: PRIORITY_DRIVE_FIT
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    shell:
        STAGE + "pipeline.fit --drive {wildcards.drive} --params {params.p:q} "
        "--trajectory {input.trajectory:q} --commanded {input.commanded:q} "
        "--slip-csv {input.slip_csv:q} --checks-from {input.checks:q} "
        "--out-fit {output.fit:q} 2> {log:q}"


rule simulate:
    input:
        fit=rules.fit.output.fit,
        trajectory=rules.trajectory.output.trajectory,
    output:
        simulation=out("simulation.csv"),
    params:
        p=params_of("model", robot=True),
    log:
        log_of("simulate"),
    benchmark:
        bench_of("simulate")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.simulate --drive {wildcards.drive} --params {params.p:q} "
        "--fit {input.fit:q} --trajectory {input.trajectory:q} "
        "--out-simulation {output.simulation:q} 2> {log:q}"


rule compare:
    input:
        simulation=rules.simulate.output.simulation,
        trajectory=rules.trajectory.output.trajectory,
    output:
        comparison=out("comparison.json"),
    params:
        p=params_of(),
    log:
        log_of("compare"),
    benchmark:
        bench_of("compare")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.compare --drive {wildcards.drive} --params {params.p:q} "
        "--simulation {input.simulation:q} --trajectory {input.trajectory:q} "
        "--out-comparison {output.comparison:q} 2> {log:q}"


rule kinematic:
    input:
        trajectory=rules.trajectory.output.trajectory,
        commanded=rules.commanded.output.commanded,
    output:
        kinematic=out("kinematic.json"),
    params:
        p=params_of(robot=True),
    log:
        log_of("kinematic"),
    benchmark:
        bench_of("kinematic")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.odometry --drive {wildcards.drive} --params {params.p:q} "
        "--trajectory {input.trajectory:q} --commanded {input.commanded:q} "
        "--out-kinematic {output.kinematic:q} 2> {log:q}"
