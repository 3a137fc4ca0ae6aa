"""Markdown tables of the node parameters, generated from the spec table in dsmc_ros.config.

    python -m dsmc_ros.docs

prints the tables that README.md carries; a test checks that the README has them verbatim, so
the documented names, defaults, ranges and live/read-only flags cannot drift from the code.
"""
from __future__ import annotations

import sys

from ..interface import CONTROLLER_NODE, PLANT_NODE
from .spec import ParameterSpec
from .table import CONTROLLER_PARAMETERS, PLANT_PARAMETERS


def _default_text(spec: ParameterSpec) -> str:
    if isinstance(spec.default, list):
        return '[' + ', '.join(repr(v) if isinstance(v, float) else str(v)
                               for v in spec.default) + ']'
    if isinstance(spec.default, float):
        return repr(spec.default)
    return str(spec.default)


def parameter_table(node: str, specs: tuple[ParameterSpec, ...]) -> str:
    """One Markdown table: name, default, range, live or read-only, description with unit."""
    lines = [f'`{node}`:', '', '| parameter | default | range | live | description |',
             '|---|---|---|---|---|']
    for spec in specs:
        live = 'read-only' if spec.read_only else 'live'
        range_text = spec.range_text().replace('|', '\\|')
        lines.append(f'| `{spec.name}` | `{_default_text(spec)}` | {range_text} | {live} | '
                     f'{spec.description} |')
    return '\n'.join(lines)


def parameter_tables() -> str:
    """The tables of both nodes, as README.md carries them."""
    return (parameter_table(PLANT_NODE, PLANT_PARAMETERS) + '\n\n'
            + parameter_table(CONTROLLER_NODE, CONTROLLER_PARAMETERS))


def main() -> int:
    """Print the parameter tables."""
    print(parameter_tables())
    return 0


if __name__ == '__main__':
    sys.exit(main())
