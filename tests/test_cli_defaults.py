"""``partcb.cli``: the CLI's defaults are the library's named constants, not literals."""

from partcb.cli import build_parser
from partcb.methods.modal import DEFAULT_XI


def test_compare_damping_default_is_the_library_default(monkeypatch):
    args = build_parser().parse_args(["compare", "paper"])
    assert args.xi == DEFAULT_XI
    # read from the constant when the parser is built, not copied as a literal
    import partcb.cli.commands as commands

    monkeypatch.setattr(commands, "DEFAULT_XI", 0.0125)
    assert build_parser().parse_args(["compare", "paper"]).xi == 0.0125
