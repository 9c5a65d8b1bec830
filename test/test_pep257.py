"""
The ament_pep257 linter (docstring conventions of ament).

It is run as the ament_python template runs it.
"""
import os

from ament_pep257.main import main
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257(monkeypatch):
    monkeypatch.chdir(REPO)
    rc = main(argv=[".", "test"])
    assert rc == 0, "Found code style errors / warnings"
