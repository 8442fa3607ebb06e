"""slipstudy: from test-drive videos and wheel logs to a validated dynamics model with wheel slip."""
import os as _os

# `python -m pipeline.<stage>` in a local Snakemake run: hand the command to the stage server, which
# has the heavy libraries imported already (pipeline/stage_server.py); returns if there is none.
if _os.environ.get("SLIPSTUDY_STAGE_SERVER"):
    from pipeline.stage_server import delegate_if_served as _delegate

    _delegate()
