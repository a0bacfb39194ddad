"""Every .msg / .srv file of rgbd_msgs parses with the official rosidl parser."""

from pathlib import Path

import pytest
from rosidl_adapter.parser import parse_message_file, parse_service_file

PACKAGE_DIR = Path(__file__).resolve().parents[1]
MESSAGES = sorted((PACKAGE_DIR / "msg").glob("*.msg"))
SERVICES = sorted((PACKAGE_DIR / "srv").glob("*.srv"))


def assert_fields_documented(path):
    """Each field line, or the block of field lines it belongs to, has a comment above it."""
    lines = [line.strip() for line in path.read_text(encoding="utf-8").splitlines()]
    for number, line in enumerate(lines):
        if not line or line.startswith("#") or line == "---":
            continue
        above = number - 1
        while above >= 0 and lines[above] not in ("", "---") and not lines[above].startswith("#"):
            above -= 1
        documented = above >= 0 and lines[above].startswith("#")
        inline = "#" in line
        assert documented or inline, f"{path.name}:{number + 1} `{line}` has no comment"


def test_interface_files_exist():
    assert len(MESSAGES) >= 8
    assert len(SERVICES) >= 3


@pytest.mark.parametrize("path", MESSAGES, ids=lambda p: p.stem)
def test_message_parses(path):
    spec = parse_message_file("rgbd_msgs", str(path))
    assert spec.msg_name == path.stem
    assert spec.fields, f"{path.name} has no fields"
    assert_fields_documented(path)


@pytest.mark.parametrize("path", SERVICES, ids=lambda p: p.stem)
def test_service_parses(path):
    spec = parse_service_file("rgbd_msgs", str(path))
    assert spec.srv_name == path.stem
    assert spec.response.fields, f"{path.name} has an empty response"
    assert_fields_documented(path)
