"""profiles/slurm: every rule of the workflow is in a group (one submission per drive, one for the
study level), so a new rule cannot silently become one SLURM job per drive and stage."""
from __future__ import annotations

import subprocess

import yaml

from tests.conftest import REPO, SNAKEMAKE, snakemake_env

PROFILE = REPO / "profiles" / "slurm" / "config.yaml"
#: `localrule: True` rules run in the Snakemake process itself and are never submitted
LOCAL_RULES = {"all", "drive_outputs"}


def test_every_rule_is_grouped():
    profile = yaml.safe_load(PROFILE.read_text())
    groups = dict(item.split("=") for item in profile["groups"])
    listed = subprocess.run([SNAKEMAKE, "--list-rules"], cwd=REPO, capture_output=True, text=True,
                            env=snakemake_env(), timeout=300)
    assert listed.returncode == 0, listed.stderr[-2000:]
    rules = {line.strip() for line in listed.stdout.splitlines() if line.strip()} - LOCAL_RULES
    assert rules and rules == set(groups), f"not grouped: {rules - set(groups)}; unknown: {set(groups) - rules}"
    assert set(groups.values()) == {"drive", "study", "report", "summary"}
    components = dict(item.split("=") for item in profile["group-components"])
    assert components["drive"] == components["report"] == "1"
    assert int(components["study"]) >= 10_000 and int(components["summary"]) >= 10_000
    assert profile["executor"] == "slurm"
    assert {"slurm_account", "slurm_partition"} <= set(profile["default-resources"])
