"""The README's parameter table is generated from the registry and must stay equal to it."""

from pathlib import Path

from harvester_common.params import markdown_table

README = Path(__file__).resolve().parents[2] / "README.md"


def test_readme_parameter_table_is_the_registry():
    text = README.read_text()
    start = text.index("<!-- parameters:begin -->") + len("<!-- parameters:begin -->")
    end = text.index("<!-- parameters:end -->")
    assert text[start:end].strip() == markdown_table(), \
        "regenerate with: .venv/bin/python -c 'from harvester_common.params import markdown_table; print(markdown_table())'"
