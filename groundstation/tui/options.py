"""The UI's own options of `groundstation fly` (argparse only: importing this loads neither
Textual nor pygame, so the headless path stays free of them)."""

from __future__ import annotations

import argparse

from groundstation.operator.mapping import DEFAULT_MAPPING_PATH


def add_ui_arguments(parser: argparse.ArgumentParser) -> None:
    """Options used without --headless (ignored with it)."""
    parser.add_argument(
        "--gamepad-mapping",
        default=str(DEFAULT_MAPPING_PATH),
        help="gamepad mapping file (default: the Xbox mapping)",
    )
    parser.add_argument("--no-gamepad", action="store_true", help="keyboard only")
