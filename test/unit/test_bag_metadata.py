"""read_bag raises only BagError for a bad bag, whatever part of its metadata.yaml is
wrong (issue 22: a custom_data that is not a mapping raised ValueError)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from chem_apc.bags import BagError, read_bag

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "bags" / "cstr_nmpc" / "bag"


def _edited(tmp_path: Path, edit) -> Path:
    bag = tmp_path / "bag"
    shutil.copytree(GOLDEN, bag)
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())
    edit(doc["rosbag2_bagfile_information"])
    (bag / "metadata.yaml").write_text(yaml.safe_dump(doc))
    return bag


def _set(key, value):
    return lambda info: info.__setitem__(key, value)


@pytest.mark.parametrize(
    "edit, needle",
    [
        (_set("custom_data", [1, 2]), "custom_data in the bag's metadata must map"),
        (_set("custom_data", "complete"), "custom_data in the bag's metadata must map"),
        (_set("custom_data", 42), "custom_data in the bag's metadata must map"),
        (_set("topics_with_message_count", {"a": 1}), ""),
        (_set("version", "nine"), ""),
        (_set("relative_file_paths", 3), ""),
        (_set("storage_identifier", ["mcap"]), ""),
    ],
    ids=["list", "text", "number", "topics", "version", "paths", "storage"],
)
def test_a_bad_metadata_field_is_a_bag_error(tmp_path, edit, needle):
    with pytest.raises(BagError, match=needle or None):
        read_bag(_edited(tmp_path, edit))


def test_the_unedited_copy_reads(tmp_path):
    data = read_bag(_edited(tmp_path, lambda info: None))
    assert data.run_status == "complete"
