"""The ``hybrid-ctrl`` command line: one sub-command per module of ``hybrid_ctrl/commands/``.

    hybrid-ctrl demo                         the project's controller on the shipped defaults
    hybrid-ctrl simulate --object NAME ...   one episode
    hybrid-ctrl COMMAND --help               every command's flags

Only the module of the command that runs is imported (the others pull in torch, Drake and
matplotlib, seconds of start-up), so a mistyped flag is answered at once.
"""

import argparse
import importlib
import pkgutil
import sys
from typing import Optional, Sequence

import hybrid_ctrl.commands as package
from hybrid_ctrl import interrupts
from plant.config import ConfigError

ALIASES = {"demo": "simulate", "report": "experiment", "label-accuracy": "train_labels"}  # a command defined in another command's module


def command_modules() -> list:
    """The sub-command modules' names (``hybrid_ctrl/commands/*.py``), without importing them."""
    return sorted(m.name for m in pkgutil.iter_modules(package.__path__))


def _requested(argv: Sequence[str]) -> Optional[str]:
    """The module of the command ``argv`` names (None for none, an option or an unknown one)."""
    name = next((a for a in argv if not a.startswith("-")), None) if argv else None
    module = ALIASES.get(name, (name or "").replace("-", "_"))
    return module if module in command_modules() else None


def build_parser(only: Optional[str] = None) -> argparse.ArgumentParser:
    """The parser of every command, or of the command module ``only`` alone."""
    parser = argparse.ArgumentParser(prog="hybrid-ctrl", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in [only] if only else command_modules():
        importlib.import_module(f"{package.__name__}.{name}").add_parser(sub)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(_requested(argv)).parse_args(argv)
    interrupts.install()  # SIGTERM ends a command as Ctrl-C does
    try:
        return interrupts.exit_code(int(args.func(args) or 0))
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM that the command did not report itself
        print("\ninterrupted", file=sys.stderr)
        return interrupts.exit_code(0, interrupted=True)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # an output that cannot be written (unwritable --out, full disk)
        print(f"error: {os_error_line(error)}", file=sys.stderr)
        return 2


def os_error_line(error: OSError) -> str:
    """``PATH: reason`` of an ``OSError`` (``reason`` alone when it names no file)."""
    reason = error.strerror or str(error)
    return f"{error.filename}: {reason}" if error.filename else reason


if __name__ == "__main__":
    sys.exit(main())
