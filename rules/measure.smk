# Measurement: the marker's track in the video, the measured motion from the drive's motion source
# (video track or motion capture), the wheels' commanded motion, the clock offset.


rule track:
    input:
        meta=meta_of,
        video=video_of,
    output:
        track=out("track.csv"),
        tracker_text=out("track_tracker.txt"),
        track_json=out("track.json"),
    params:
        p=params_of("tracking", "checks", robot=True),
    log:
        log_of("track"),
    benchmark:
        bench_of("track")
    priority: PRIORITY_JOINT_FIT_PATH
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    shell:
        STAGE + "pipeline.track --drive {wildcards.drive} --params {params.p:q} "
        "--meta {input.meta:q} --video {input.video:q} "
        "--out-track {output.track:q} --out-tracker-text {output.tracker_text:q} "
        "--out-track-json {output.track_json:q} 2> {log:q}"


rule measured:
    input:
        unpack(measured_inputs),
        meta=meta_of,
    output:
        measured=out("measured.csv"),
    params:
        p=params_of(),
        source=measured_args,
    log:
        log_of("measured"),
    benchmark:
        bench_of("measured")
    priority: PRIORITY_JOINT_FIT_PATH
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.measured --drive {wildcards.drive} --params {params.p:q} "
        "--meta {input.meta:q} {params.source} --out-measured {output.measured:q} 2> {log:q}"


rule commanded:
    input:
        meta=meta_of,
        wheel_log=wheel_log_of,
    output:
        commanded=out("commanded.csv"),
    params:
        p=params_of(robot=True),
    log:
        log_of("commanded"),
    benchmark:
        bench_of("commanded")
    priority: PRIORITY_JOINT_FIT_PATH
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.wheels --drive {wildcards.drive} --params {params.p:q} "
        "--meta {input.meta:q} --wheel-log {input.wheel_log:q} "
        "--out-commanded {output.commanded:q} 2> {log:q}"


rule sync:
    input:
        meta=meta_of,
        measured=rules.measured.output.measured,
        commanded=rules.commanded.output.commanded,
        wheel_log=wheel_log_of,
    output:
        sync=out("sync.json"),
    params:
        p=params_of("sync", "trajectory", "checks"),
    log:
        log_of("sync"),
    benchmark:
        bench_of("sync")
    priority: PRIORITY_JOINT_FIT_PATH
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.sync --drive {wildcards.drive} --params {params.p:q} "
        "--meta {input.meta:q} --measured {input.measured:q} --commanded {input.commanded:q} "
        "--wheel-log {input.wheel_log:q} --out-sync {output.sync:q} 2> {log:q}"


rule trajectory:
    input:
        measured=rules.measured.output.measured,
        sync=rules.sync.output.sync,
    output:
        trajectory=out("trajectory.csv"),
        trajectory_json=out("trajectory.json"),
    params:
        p=params_of("trajectory", "checks", robot=True),
    log:
        log_of("trajectory"),
    benchmark:
        bench_of("trajectory")
    priority: PRIORITY_JOINT_FIT_PATH
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.trajectory --drive {wildcards.drive} --params {params.p:q} "
        "--measured {input.measured:q} --sync {input.sync:q} "
        "--out-trajectory {output.trajectory:q} --out-trajectory-json {output.trajectory_json:q} "
        "2> {log:q}"


rule tracker_comparison:
    input:
        meta=meta_of,
        track=rules.track.output.track,
        tracker=tracker_file_of,
    output:
        comparison=out("tracker_comparison.json"),
    params:
        p=params_of(),
    log:
        log_of("tracker_comparison"),
    benchmark:
        bench_of("tracker_comparison")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        STAGE + "pipeline.tracker_io --drive {wildcards.drive} --params {params.p:q} "
        "--meta {input.meta:q} --track {input.track:q} --tracker {input.tracker:q} "
        "--out-comparison {output.comparison:q} 2> {log:q}"
