# Study-level fits across the drives of each robot/surface, and the prediction of every drive from
# the others of its robot/surface (leave one out).


def group_peers(drive_id):
    """The drives sharing this drive's robot and surface (itself included), sorted."""
    group = DRIVES[drive_id].group
    return [d for d in DRIVE_IDS if DRIVES[d].group == group]


def drives_spec(ids):
    """JSON naming each drive's robot, surface and model inputs (for --drives-json)."""
    return json.dumps(
        {
            d: {
                "robot": DRIVES[d].robot,
                "surface": DRIVES[d].surface,
                "trajectory": f"{RES}/{d}/trajectory.csv",
                "commanded": f"{RES}/{d}/commanded.csv",
            }
            for d in ids
        },
        sort_keys=True,
    )


def model_inputs(ids):
    return [f"{RES}/{d}/{name}" for d in ids for name in ("trajectory.csv", "commanded.csv")]


rule surfaces:
    input:
        model_inputs(DRIVE_IDS),
    output:
        odometry=f"{RES}/study/odometry.json",
        surfaces=f"{RES}/study/surfaces.json",
    params:
        p=json.dumps(
            {k: config[k] for k in ("robots", "prediction", "model")}, sort_keys=True
        ),
        spec=drives_spec(DRIVE_IDS),
    log:
        f"{RES}/study/logs/surfaces.log",
    benchmark:
        f"{RES}/study/benchmarks/surfaces.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    shell:
        "python -m pipeline.surfaces --drive study --params {params.p:q} "
        "--drives-json {params.spec:q} --out-odometry {output.odometry:q} "
        "--out-surfaces {output.surfaces:q} 2> {log:q}"


rule predict:
    input:
        lambda wc: model_inputs(group_peers(wc.drive)),
    output:
        prediction_csv=out("prediction.csv"),
        prediction_json=out("prediction.json"),
    params:
        p=params_of("prediction", "model", robot=True),
        spec=lambda wc: drives_spec(group_peers(wc.drive)),
    log:
        log_of("predict"),
    benchmark:
        bench_of("predict")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    shell:
        "python -m pipeline.predict --drive {wildcards.drive} --params {params.p:q} "
        "--drives-json {params.spec:q} --out-prediction-csv {output.prediction_csv:q} "
        "--out-prediction-json {output.prediction_json:q} 2> {log:q}"
