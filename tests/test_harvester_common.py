"""harvester_common: what sim/ and host/ share, importable by either without the other."""

import os
import subprocess
import sys

import pytest

from harvester_common import storage, trace
from harvester_common.errors import UserError


def loaded_after(statement: str) -> list[str]:
    """The sim, host and numba modules a fresh interpreter holds after running `statement`."""
    code = (f"import sys; {statement}; "
            "print(' '.join(m for m in sys.modules if m.split('.')[0] in ('sim', 'host', 'numba')))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    return p.stdout.split()


def test_the_shared_module_imports_neither_side_nor_the_compiler():
    assert loaded_after("import harvester_common.errors, harvester_common.storage, "
                        "harvester_common.trace, harvester_common.params") == []


def test_the_nest_export_reads_trace_kinds_without_the_kernel():
    assert "sim.kernel" not in loaded_after("import host.nest.export")


def test_host_errors_are_the_shared_user_error():
    from host.nest.db import UserError as nest_user_error
    from host.robot.link import UserError as link_user_error
    from sim.api import UserError as api_user_error

    assert nest_user_error is link_user_error is api_user_error is UserError


def test_the_kernel_writes_the_shared_trace_kinds():
    from sim import kernel

    kinds = [trace.TR_DEPART, trace.TR_SEARCH_START, trace.TR_STEP, trace.TR_FIND, trace.TR_NEST,
             trace.TR_PHEROMONE]
    assert [kernel.TR_DEPART, kernel.TR_SEARCH_START, kernel.TR_STEP, kernel.TR_FIND, kernel.TR_NEST,
            kernel.TR_PHEROMONE] == kinds == list(range(len(trace.TRACE_EVENTS)))


def test_atomic_file_replaces_the_target_only_when_complete(tmp_path):
    target = tmp_path / "log.csv"
    target.write_text("old\n")
    with pytest.raises(RuntimeError):
        with storage.atomic_file(target, "w") as f:
            f.write("half of a new fi")
            raise RuntimeError("interrupted")
    assert target.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["log.csv"]  # no temporary file left beside it
    with storage.atomic_file(target, "w") as f:
        f.write("new\r\n")  # text mode without newline translation, as csv wants
    assert target.read_bytes() == b"new\r\n"


def test_atomic_file_gets_the_mode_a_plain_open_gives(tmp_path):
    plain = tmp_path / "plain"
    plain.write_bytes(b"x")
    storage.write_bytes_atomic(tmp_path / "atomic", b"x")
    assert (tmp_path / "atomic").stat().st_mode == plain.stat().st_mode


def test_atomic_file_refuses_a_folder_and_an_unknown_mode(tmp_path):
    with pytest.raises(IsADirectoryError):
        storage.write_text_atomic(tmp_path, "x")
    with pytest.raises(ValueError, match="mode"):
        with storage.atomic_file(tmp_path / "f", "a"):
            pass
    assert not (tmp_path / "f").exists()


def test_a_marked_block_is_replaced_between_its_markers_and_nothing_else(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("head\n<!-- t:begin -->\nold\nlines\n<!-- t:end -->\ntail <!-- u:begin -->\n")
    storage.replace_marked_block(readme, "t", "new | table")
    assert readme.read_text() == "head\n<!-- t:begin -->\nnew | table\n<!-- t:end -->\ntail <!-- u:begin -->\n"
    storage.replace_marked_block(readme, "t", "again")  # the markers stay, so it can be done again
    assert "<!-- t:begin -->\nagain\n<!-- t:end -->" in readme.read_text()
    for bad in ("no markers\n", "<!-- t:end -->\n<!-- t:begin -->\n", "<!-- t:begin -->\n<!-- t:begin -->\n<!-- t:end -->"):
        readme.write_text(bad)
        with pytest.raises(UserError, match="needs one <!-- t:begin -->"):
            storage.replace_marked_block(readme, "t", "x")
        assert readme.read_text() == bad  # left as it was
