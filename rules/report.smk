# Reports: figures, one HTML page and one Rerun recording per drive, validation against truth,
# and the study summary across drives.


rule validate:
    input:
        unpack(validation_inputs),
        meta=meta_of,
        track=rules.track.output.track,
        trajectory=rules.trajectory.output.trajectory,
        sync=rules.sync.output.sync,
        slip_json=rules.slip.output.slip_json,
    output:
        validation=report(
            out("validation.json"),
            caption="../report/captions/validation.rst",
            category="{drive}",
            subcategory="tables",
        ),
    params:
        p=params_of("sync", "trajectory"),
        optional=optional_file_args("truth", "measured", "commanded"),
    log:
        log_of("validate"),
    benchmark:
        bench_of("validate")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.validate --drive {wildcards.drive} --params {params.p:q} "
        "--meta {input.meta:q} {params.optional} --track {input.track:q} "
        "--trajectory {input.trajectory:q} --sync {input.sync:q} --slip-json {input.slip_json:q} "
        "--out-validation {output.validation:q} 2> {log:q}"


rule plots:
    input:
        unpack(paper_model_inputs),
        trajectory=rules.trajectory.output.trajectory,
        commanded=rules.commanded.output.commanded,
        slip_csv=rules.slip.output.slip_csv,
        slip_json=rules.slip.output.slip_json,
        fit=rules.fit.output.fit,
        prediction=rules.predict.output.prediction_csv,
    output:
        **{
            name: report(
                out(f"plots/{name}.png"),
                caption=f"../report/captions/{name}.rst",
                category="{drive}",
                subcategory="figures",
            )
            for name in PLOTS
        },
    params:
        p=params_of(robot=True),
        plots_dir=lambda wc, output: os.path.dirname(output[0]),
        model=optional_file_args("simulation"),
    log:
        log_of("plots"),
    benchmark:
        bench_of("plots")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        STAGE + "pipeline.plots --drive {wildcards.drive} --params {params.p:q} "
        "--trajectory {input.trajectory:q} --commanded {input.commanded:q} "
        "--slip-csv {input.slip_csv:q} --slip-json {input.slip_json:q} --fit {input.fit:q} "
        "{params.model} --prediction {input.prediction:q} "
        "--out-dir {params.plots_dir:q} 2> {log:q}"


rule drive_report:
    input:
        unpack(optional_inputs),
        unpack(paper_model_inputs),
        meta=meta_of,
        plots=rules.plots.output,
        sync=rules.sync.output.sync,
        slip_json=rules.slip.output.slip_json,
        fit=rules.fit.output.fit,
        prediction_json=rules.predict.output.prediction_json,
        trajectory_json=rules.trajectory.output.trajectory_json,
        # the slip fits' clock shifts of the drive, shown with its sync
        surface_fit=lambda wc: surface_fit_path(DRIVES[wc.drive].robot, DRIVES[wc.drive].surface),
        fold_fit=lambda wc: fold_fit_path(wc.drive),
    output:
        report=report(
            out("report.html"),
            caption="../report/captions/report.rst",
            category="{drive}",
            subcategory="pages",
        ),
    params:
        p=params_of(),
        plots_dir=lambda wc, input: os.path.dirname(input.plots[0]),
        optional=optional_args,
        model=optional_file_args("comparison"),
    log:
        log_of("report"),
    benchmark:
        bench_of("report")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.report --drive {wildcards.drive} --params {params.p:q} "
        "--meta {input.meta:q} --plots-dir {params.plots_dir:q} --sync {input.sync:q} "
        "--slip-json {input.slip_json:q} --fit {input.fit:q} {params.model} "
        "--trajectory-json {input.trajectory_json:q} --prediction-json {input.prediction_json:q} "
        "--surface-fit {input.surface_fit:q} --fold-fit {input.fold_fit:q} "
        "{params.optional} --out-report {output.report:q} 2> {log:q}"


rule recording:
    input:
        unpack(video_inputs),
        unpack(paper_model_inputs),
        unpack(video_reference_inputs),
        meta=meta_of,
        sync=rules.sync.output.sync,
        trajectory=rules.trajectory.output.trajectory,
        commanded=rules.commanded.output.commanded,
        slip_csv=rules.slip.output.slip_csv,
        fit=rules.fit.output.fit,
        prediction_csv=rules.predict.output.prediction_csv,
        prediction_json=rules.predict.output.prediction_json,
    output:
        recording=out("recording.rrd"),
    params:
        p=params_of(robot=True),
        optional=optional_file_args("video", "track", "simulation", "validation"),
    log:
        log_of("recording"),
    benchmark:
        bench_of("recording")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=30,
    shell:
        STAGE + "pipeline.recording --drive {wildcards.drive} --params {params.p:q} "
        "--meta {input.meta:q} {params.optional} "
        "--sync {input.sync:q} --trajectory {input.trajectory:q} --commanded {input.commanded:q} "
        "--slip-csv {input.slip_csv:q} --fit {input.fit:q} "
        "--prediction-csv {input.prediction_csv:q} --prediction-json {input.prediction_json:q} "
        "--out-recording {output.recording:q} 2> {log:q}"


rule study:
    input:
        study_inputs,
        odometry=rules.surfaces.output.odometry,
        surfaces=rules.surfaces.output.surfaces,
    output:
        summary=report(
            f"{RES}/study/summary.csv",
            caption="../report/captions/summary.rst",
            category="study",
        ),
        report=f"{RES}/study/report.html",
        prediction=f"{RES}/study/prediction.csv",
    params:
        drives=DRIVE_IDS,
        results_dir=lambda wc, output: os.path.dirname(os.path.dirname(output.summary)),
    log:
        f"{RES}/study/logs/study.log",
    benchmark:
        f"{RES}/study/benchmarks/study.tsv"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.study --drive study --results-dir {params.results_dir:q} "
        "--drives {params.drives:q} --out-summary {output.summary:q} "
        "--out-report {output.report:q} --out-prediction {output.prediction:q} "
        "--odometry {input.odometry:q} --surfaces {input.surfaces:q} 2> {log:q}"


# A drive failed (with --keep-going the others finished, the study rule did not run): the study page
# still lists every drive, marking the failed ones with their error and never linking their pages
# (anything left there from an earlier run would be stale).
onstart:
    start_fork_server()


onsuccess:
    stop_fork_server()


onerror:
    import subprocess

    stop_fork_server()
    if DRIVE_IDS and os.path.isdir(RES):
        subprocess.run([sys.executable, "-m", "pipeline.study", "--drive", "study", "--partial",
                        "--results-dir", RES, "--drives", *DRIVE_IDS,
                        "--out-summary", f"{RES}/study/summary.csv",
                        "--out-report", f"{RES}/study/report.html"], check=False)


# One target per drive that builds all of it (figures, page, recording, checks):
# `snakemake results/<drive>/outputs.txt` (the file lists the drive's outputs).
rule drive_outputs:
    input:
        lambda wc: [t for t in drive_targets(wc.drive) if not t.endswith("/outputs.txt")],
    output:
        listing=out("outputs.txt"),
    localrule: True
    run:
        from pipeline.io import atomic_path

        with atomic_path(output.listing) as tmp:
            tmp.write_text("".join(f"{os.path.relpath(p, os.path.dirname(output.listing))}\n"
                                   for p in sorted(input)), encoding="utf-8")
