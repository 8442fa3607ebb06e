"""The names and captions of one drive's figures (``plots/<name>.png``); imports nothing, so the
report stage, which only shows the figures, starts without numpy, pandas or matplotlib."""

# figure name (file stem) -> caption; the names are exactly PLOTS of rules/common.smk
FIGURES: dict[str, str] = {
    "fig05_distance": "Distance from the wheels vs the tracked point over time (paper Fig. 5)",
    "fig06_velocity": "Velocity from the wheels vs tracked, whole run (paper Fig. 6)",
    "fig07_velocity_first_phase": "Velocity of each wheel vs tracked, first (accelerate) phase (paper Fig. 7)",
    "fig08_velocity_last_phase": "Velocity of each wheel vs tracked, last (brake) phase (paper Fig. 8)",
    "fig09_trajectory": "Trajectory in the plane: tracked point, simulated point and wheel tracks (paper Fig. 9)",
    "fig10_torque": "Fitted effective drive torque course, left and right side, ±1 standard error (paper Fig. 10)",
    "fig11_velocity_sim": "Goodness of fit: velocity tracked vs simulated with the torque fitted to this drive (paper Fig. 11)",
    "fig12_distance_sim": "Goodness of fit: distance tracked vs simulated with the torque fitted to this drive (paper Fig. 12)",
    "slip_ratio": "Slip ratio over time, background shaded by phase",
    "wheel_forces": "Per-wheel longitudinal ground forces of the simulation, with the friction limit",
    "prediction": "The drive predicted from its wheel log and initial pose by each model (parameters fitted "
                  "on the other drives of its robot/surface) against the tracked point, and the distance "
                  "between them over time",
}

#: the paper model's figures: where the model does not apply (fit.json ``applies: false``, a
#: mecanum robot) they are not drawn, and the report says why instead of showing them
MODEL_FIGURES: tuple[str, ...] = ("fig10_torque", "fig11_velocity_sim", "fig12_distance_sim",
                                  "wheel_forces")
