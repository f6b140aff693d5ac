"""``python -m orientflow``: the Hydra experiment app (same as the ``orientflow`` command)."""

from orientflow.app import command

if __name__ == "__main__":
    command()
