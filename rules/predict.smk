# Study-level fits across the drives of each robot/surface (one job per robot/surface, joined into
# study/odometry.json and study/surfaces.json), the fit of every prediction fold, and the
# prediction of every drive from the other folds of its robot/surface (leave one out up to
# prediction.max_folds drives, k-fold beyond: pipeline.surfaces.prediction_folds).


def group_peers(drive_id):
    """The drives sharing this drive's robot and surface (itself included), sorted."""
    group = DRIVES[drive_id].group
    return [d for d in DRIVE_IDS if DRIVES[d].group == group]


def model_files(d):
    """A drive's model inputs: trajectory, wheel log, sync.json (the clock offset's uncertainty) and
    (tracked in a video) track.json (the calibration's scale uncertainty): the slip model's fit uses both."""
    files = {
        "trajectory": f"{RES}/{d}/trajectory.csv",
        "commanded": f"{RES}/{d}/commanded.csv",
        "sync": f"{RES}/{d}/sync.json",
    }
    if DRIVES[d].motion_source == "video":
        files["track"] = f"{RES}/{d}/track.json"
    return files


def drives_spec(ids):
    """JSON naming each drive's robot, surface and model inputs (for --drives-json)."""
    return json.dumps(
        {
            d: {
                "robot": DRIVES[d].robot,
                "surface": DRIVES[d].surface,
                "marker": DRIVES[d].marker,
                "marker_body_xy_m": DRIVES[d].marker_body_xy_m,
                "marker_body_xy_uncertainty_m": DRIVES[d].marker_body_xy_uncertainty_m,
                **model_files(d),
            }
            for d in ids
        },
        sort_keys=True,
    )


def model_inputs(ids):
    return [f for d in ids for f in model_files(d).values()]


def surface_drives(wc):
    """The drives of the robot/surface named by the wildcards robot and surface, sorted."""
    ids = [
        d
        for d in DRIVE_IDS
        if DRIVES[d].robot == wc.robot and DRIVES[d].surface == wc.surface
    ]
    if not ids:
        raise WorkflowError(f"no drive on robot {wc.robot!r}, surface {wc.surface!r}")
    return ids


def surface_fit_path(robot, surface):
    return f"{RES}/study/surfaces/{robot}/{surface}.json"


def surface_params(wc):
    """--params of a fit of the robot/surface named by the wildcards: prediction, model, its robot."""
    return json.dumps(
        {
            "prediction": config["prediction"],
            "model": config["model"],
            "robot": dict(config["robots"][wc.robot], name=wc.robot),
        },
        sort_keys=True,
    )


#: ``(robot, surface)`` of every robot/surface with a drive, sorted
SURFACE_GROUPS = sorted({(DRIVES[d].robot, DRIVES[d].surface) for d in DRIVE_IDS})


#: ``(max_folds, max_training_drives)`` of config ``prediction``: how a robot/surface's drives are
#: split into folds, and how many of its training drives a fold is fitted on (pipeline.surfaces)
FOLD_SETTINGS = (config["prediction"]["max_folds"], config["prediction"]["max_training_drives"])


rule surface_fit:
    input:
        lambda wc: model_inputs(surface_drives(wc)),
    output:
        fit=surface_fit_path("{robot}", "{surface}"),
    wildcard_constraints:
        robot="[^/]+",
        surface="[^/]+",
    params:
        p=surface_params,
        spec=lambda wc: drives_spec(surface_drives(wc)),
    log:
        f"{RES}/study/logs/surface_fit_{{robot}}_{{surface}}.log",
    benchmark:
        f"{RES}/study/benchmarks/surface_fit_{{robot}}_{{surface}}.tsv"
    priority: PRIORITY_JOINT_FIT_PATH
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    shell:
        STAGE + "pipeline.surface_fit --drive study --params {params.p:q} "
        "--drives-json {params.spec:q} --out {output.fit:q} 2> {log:q}"


rule surfaces:
    input:
        fits=[surface_fit_path(r, s) for r, s in SURFACE_GROUPS],
    output:
        odometry=f"{RES}/study/odometry.json",
        surfaces=f"{RES}/study/surfaces.json",
    log:
        f"{RES}/study/logs/surfaces.log",
    benchmark:
        f"{RES}/study/benchmarks/surfaces.tsv"
    threads: 1
    resources:
        mem_mb=500,
        runtime=10,
    shell:
        STAGE + "pipeline.surfaces --drive study --fits {input.fits:q} "
        "--out-odometry {output.odometry:q} --out-surfaces {output.surfaces:q} 2> {log:q}"


def fold_of(drive_id):
    """``(robot, surface, fold index)`` of a drive's prediction fold (pipeline.surfaces.prediction_folds)."""
    from pipeline.surfaces import prediction_folds

    d = DRIVES[drive_id]
    folds = prediction_folds(group_peers(drive_id), config["prediction"]["max_folds"])
    k = next(i for i, ids in enumerate(folds) if drive_id in ids)
    return d.robot, d.surface, k


def fold_drives(wc):
    """``(held out, fitted on)`` of the fold named by the wildcards robot, surface, fold."""
    from pipeline.surfaces import fold_training

    return fold_training(surface_drives(wc), int(wc.fold), *FOLD_SETTINGS)


def in_sample_inputs(wc):
    """An in-sample fold (a lone drive on its robot/surface, fitted on itself) has the fit of its
    robot/surface (rule surface_fit): it takes the fitted models from there instead of fitting them
    again, and waits for that fit only."""
    held, train = fold_drives(wc)
    return {"surface_fit": surface_fit_path(wc.robot, wc.surface)} if held == train else {}


def training_commanded(drive_id):
    """``{drive id: commanded.csv}`` of the drives a drive's fold is fitted on (none in sample): the
    prediction compares the drive's wheel log with theirs (check prediction_outside_training)."""
    from pipeline.surfaces import fold_training

    robot, surface, k = fold_of(drive_id)
    held, train = fold_training(group_peers(drive_id), k, *FOLD_SETTINGS)
    return {} if held == train else {d: f"{RES}/{d}/commanded.csv" for d in train}


def fold_fit_path(drive_id):
    robot, surface, k = fold_of(drive_id)
    return f"{RES}/study/folds/{robot}/{surface}/fold{k}.json"


rule fold_fit:
    input:
        lambda wc: model_inputs(fold_drives(wc)[1]),
        unpack(in_sample_inputs),
    output:
        fit=f"{RES}/study/folds/{{robot}}/{{surface}}/fold{{fold}}.json",
    wildcard_constraints:
        robot="[^/]+",
        surface="[^/]+",
        fold="[0-9]+",
    params:
        p=surface_params,
        spec=lambda wc: drives_spec(fold_drives(wc)[1]),
        held=lambda wc: json.dumps(fold_drives(wc)[0]),
        surface_fit=optional_file_args("surface_fit"),
    log:
        f"{RES}/study/logs/fold_fit_{{robot}}_{{surface}}_{{fold}}.log",
    benchmark:
        f"{RES}/study/benchmarks/fold_fit_{{robot}}_{{surface}}_{{fold}}.tsv"
    priority: PRIORITY_JOINT_FIT_PATH
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    shell:
        STAGE + "pipeline.fold_fit --drive study --params {params.p:q} "
        "--drives-json {params.spec:q} --held-out {params.held:q} --fold {wildcards.fold} "
        "--out {output.fit:q} {params.surface_fit} 2> {log:q}"


rule predict:
    input:
        lambda wc: model_inputs([wc.drive]),
        fits=lambda wc: fold_fit_path(wc.drive),
        training=lambda wc: sorted(training_commanded(wc.drive).values()),
    output:
        prediction_csv=out("prediction.csv"),
        prediction_json=out("prediction.json"),
    params:
        p=params_of("prediction", "model", "checks", robot=True),
        spec=lambda wc: drives_spec([wc.drive]),
        training=lambda wc: json.dumps(training_commanded(wc.drive), sort_keys=True),
    log:
        log_of("predict"),
    benchmark:
        bench_of("predict")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    shell:
        STAGE + "pipeline.predict --drive {wildcards.drive} --params {params.p:q} "
        "--drives-json {params.spec:q} --fits {input.fits:q} "
        "--training-commanded-json {params.training:q} "
        "--out-prediction-csv {output.prediction_csv:q} "
        "--out-prediction-json {output.prediction_json:q} 2> {log:q}"
