from pipeline.cli import run_stage
from pipeline.sync.stage import main

if __name__ == "__main__":
    run_stage(main, stage="sync")
