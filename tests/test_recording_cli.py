"""``python -m recording`` on files that are not recordings (issue 11, defect 10)."""

from __future__ import annotations

import os

import pytest

from recording.__main__ import main


@pytest.mark.parametrize("content, match", [
    (b"", r"is empty, not a rerun recording"),
    (b"garbage\n", r"is not a readable rerun recording \(.rrd\)"),
    (os.urandom(4096), r"is not a readable rerun recording \(.rrd\)"),
    (b"RRF2" + os.urandom(2000), r"is not a readable rerun recording \(.rrd\)"),
])
def test_not_a_recording_gives_a_message(tmp_path, capsys, content, match):
    import re

    path = tmp_path / "x.rrd"
    path.write_bytes(content)
    assert main([str(path)]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and "x.rrd" in err and "Traceback" not in err
