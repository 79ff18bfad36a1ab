"""The documentation: every example of the README and the CLI guide runs as written
(examples are tests too).

The Python blocks of README.md run as they are; the ``partcb ...`` commands of the shell
blocks of README.md and docs/cli.md run in order, page by page, in a fresh folder.
"""

import re
import shlex
from pathlib import Path

import pytest

from partcb.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: the pages whose ``partcb`` commands run as written (each starts with ``partcb example``)
PAGES = [README, ROOT / "docs" / "cli.md"]


def _blocks(path: Path, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", path.read_text(), flags=re.S)


def _commands(path: Path) -> list[list[str]]:
    """Every ``partcb ...`` command of the page's shell blocks, in order."""
    return [
        shlex.split(part.strip())
        for block in _blocks(path, "bash")
        for line in block.splitlines()
        for part in line.split("&&")
        if part.strip().startswith("partcb ")
    ]


BLOCKS = _blocks(README, "python")
COMMANDS = {p.relative_to(ROOT).as_posix(): _commands(p) for p in PAGES}
#: the long runs: tests/test_paper.py and tests/test_compare.py run them (run_paper,
#: compare paper); here they are parsed as written
LONG = {("paper",), ("compare", "paper")}


def test_readme_has_examples():
    assert BLOCKS and all(COMMANDS.values())


def test_readme_is_a_front_page():
    text = README.read_text()
    assert len(text.splitlines()) <= 150
    assert len(BLOCKS) == 1  # one Python example
    links = set(re.findall(r"\]\((docs/[^)#]+)", text))
    assert links and all((ROOT / link).is_file() for link in links), links


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_example_runs(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(README), "exec"), {"__name__": "__readme__"})


@pytest.mark.parametrize("page", sorted(COMMANDS))
def test_shell_examples_run_as_written(page, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    ran = 0
    for argv in COMMANDS[page]:
        args = argv[1:]
        if tuple(a for a in args[:2] if not a.startswith("-")) in LONG:
            build_parser().parse_args(args)  # the options exist as written
            continue
        rc = main(args)
        assert rc == 0, (page, argv, capsys.readouterr().err)
        ran += 1
    assert ran >= 3  # example, then at least two commands on the exported truss


def test_the_first_command_installs_what_the_examples_need():
    shell = _blocks(README, "bash")
    first = next(line for block in shell for line in block.splitlines() if "pip install" in line)
    extras = set(re.search(r'pip install "\.\[([^\]]*)\]"', first).group(1).split(","))
    commands = [a for page in COMMANDS.values() for a in page]

    def metis(a):  # reduce --subdomains N > 1, or compare on a model file (default 2)
        if "--subdomains" in a:
            return a[a.index("--subdomains") + 1] != "1"
        return a[1] == "compare" and "paper" not in a and "--partition" not in a

    uses_metis = any(metis(a) for a in commands)
    uses_control = any(a[1] == "compare" for a in commands)  # balanced truncation
    assert (not uses_metis or "metis" in extras) and (not uses_control or "control" in extras)
