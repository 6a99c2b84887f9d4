"""The ``sketchmotion`` console script: the command line, with Ctrl-C during start-up (the
imports of torch and scipy take seconds) ending it quietly like Ctrl-C later on."""
import sys


def main() -> int:
    try:
        from .cli import main as run
        return run()
    except KeyboardInterrupt:
        print("sketchmotion: interrupted", file=sys.stderr)
        return 130
