"""Sub-commands of ``hybrid-ctrl`` beyond info/simulate/demo, one module each.

Each module defines ``add_parser(subparsers)``, which adds its parser and sets ``func`` (a
callable taking the parsed args and returning an exit code); ``hybrid_ctrl.cli`` finds them.
"""
