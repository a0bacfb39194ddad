"""The rosbags typestore registers rgbd_msgs exactly as rosidl generated it."""

import json
from pathlib import Path

import pytest

from rgbd_camera.typestore import TypestoreError, installed_msg_dir, rgbd_typestore


def generated_type_hashes():
    """Type hashes rosidl wrote next to the installed .msg files (share/rgbd_msgs/msg/*.json)."""
    hashes = {}
    for path in sorted(installed_msg_dir().glob("*.json")):
        for entry in json.loads(path.read_text(encoding="utf-8"))["type_hashes"]:
            hashes[entry["type_name"]] = entry["hash_string"]
    return hashes


def test_every_installed_message_is_registered():
    names = {f"rgbd_msgs/msg/{p.stem}" for p in installed_msg_dir().glob("*.msg")}
    assert len(names) >= 8
    assert names <= set(rgbd_typestore().types)


@pytest.mark.parametrize("type_name", sorted(generated_type_hashes()))
def test_type_hash_equals_rosidl(type_name):
    # rosidl's JSON also lists the standard types each message depends on
    assert rgbd_typestore().hash_rihs01(type_name) == generated_type_hashes()[type_name]


def test_typestore_is_cached():
    assert rgbd_typestore() is rgbd_typestore()


def test_empty_folder_is_an_error(tmp_path):
    with pytest.raises(TypestoreError, match=r"no \.msg files in"):
        rgbd_typestore(tmp_path)


def test_unparsable_definition_names_the_file(tmp_path):
    (tmp_path / "Broken.msg").write_text("float64[ x\n", encoding="utf-8")
    with pytest.raises(TypestoreError, match=r"cannot parse .*Broken\.msg"):
        rgbd_typestore(Path(tmp_path))
