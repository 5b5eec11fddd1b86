"""The README's parameter tables are generated from the code and may not drift from it."""

import importlib.util
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _tables_module():
    spec = importlib.util.spec_from_file_location('readme_tables',
                                                  REPO / 'tools' / 'readme_tables.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_parameter_tables_match_the_code():
    tables = _tables_module()
    readme = (REPO / 'README.md').read_text()
    assert tables.block() in readme, (
        'README parameter tables are stale: run .venv/bin/python tools/readme_tables.py --write')


def test_readme_names_the_two_commands():
    readme = (REPO / 'README.md').read_text()
    assert 'make demo' in readme and 'make test' in readme
