"""The docs stay honest: generated parameter tables, the linked sections, working links."""

import importlib.util
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
NODES = REPO / 'docs' / 'NODES.md'
#: The sections of docs/NODES.md that node docstrings and other docs link to.
NODES_SECTIONS = ('dynamics', 'kinematics', 'torque_controller', 'bringup', 'bag',
                  'Lockstep answer tag', 'Time and stamps', 'Rejections', 'Diagnostics',
                  'Parameters')


def _tables_module():
    spec = importlib.util.spec_from_file_location('readme_tables',
                                                  REPO / 'tools' / 'readme_tables.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, spaces to '-', punctuation dropped."""
    return re.sub(r'[^\w\- ]', '', heading.strip().lower()).replace(' ', '-')


def _anchors(path: Path) -> set[str]:
    return {_anchor(m[1]) for m in re.finditer(r'^#{1,6} (.+)$', path.read_text(), re.M)}


def test_parameter_tables_match_the_code():
    tables = _tables_module()
    assert tables.block() in NODES.read_text(), (
        'docs/NODES.md parameter tables are stale: run .venv/bin/python tools/readme_tables.py '
        '--write')


def test_nodes_md_has_the_linked_sections():
    headings = re.findall(r'^## (.+)$', NODES.read_text(), re.M)
    for section in NODES_SECTIONS:
        assert section in headings, f'docs/NODES.md lacks the section "## {section}"'


def test_readme_names_the_commands_and_stays_a_manual():
    readme = (REPO / 'README.md').read_text()
    for command in ('make demo', 'make test', 'make test-fast'):
        assert command in readme, command
    assert len(readme.splitlines()) <= 250


def test_relative_links_of_the_docs_resolve():
    """Every relative link of README.md and docs/*.md names an existing file (and section)."""
    documents = [REPO / 'README.md', REPO / 'bench' / 'README.md', REPO / 'bags' / 'README.md',
                 *sorted((REPO / 'docs').glob('*.md'))]
    broken = []
    for doc in documents:
        for target in re.findall(r'\]\(([^)\s]+)\)', doc.read_text()):
            if re.match(r'[a-z]+:', target):
                continue  # http:, https:, mailto:
            file_part, _, fragment = target.partition('#')
            path = (doc.parent / file_part).resolve() if file_part else doc
            if not path.exists():
                broken.append(f'{doc.relative_to(REPO)}: {target} (no such file)')
            elif fragment and path.suffix == '.md' and fragment not in _anchors(path):
                broken.append(f'{doc.relative_to(REPO)}: {target} (no such section)')
    assert not broken, broken
