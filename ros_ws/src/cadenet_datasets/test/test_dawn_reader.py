import numpy as np
import pytest

from cadenet_common.shared_data import shared_dir
from cadenet_datasets.dawn import is_truncated_jpeg, iter_samples, load_image, read_voc

DAWN = shared_dir() / "dawn"

VOC = """<annotation><size><width>100</width><height>50</height></size>
<object><name>car</name><bndbox><xmin>1</xmin><ymin>2</ymin><xmax>30</xmax><ymax>40</ymax></bndbox></object>
<object><name>Truck</name><bndbox><xmin>5</xmin><ymin>6</ymin><xmax>7</xmax><ymax>8</ymax></bndbox></object>
<object><name>unicorn</name><bndbox><xmin>5</xmin><ymin>6</ymin><xmax>7</xmax><ymax>8</ymax></bndbox></object>
</annotation>"""


def test_read_voc_maps_names_to_coco_ids(tmp_path):
    (tmp_path / "a.xml").write_text(VOC)
    boxes, width, height, unknown = read_voc(tmp_path / "a.xml")
    assert (width, height) == (100, 50)
    assert boxes.class_ids.tolist() == [2, 7] and unknown == ["unicorn"]
    np.testing.assert_allclose(boxes.boxes[0], [1, 2, 30, 40])


def test_undecodable_image_raises(tmp_path):
    (tmp_path / "x.jpg").write_bytes(b"nope")
    with pytest.raises(ValueError, match="cannot decode"):
        load_image(tmp_path / "x.jpg")


@pytest.mark.skipif(not DAWN.is_dir(), reason=f"DAWN not found at {DAWN}")
def test_dawn_counts_match_the_release():
    samples = list(iter_samples(DAWN))
    by_condition = {}
    for s in samples:
        by_condition[s.condition] = by_condition.get(s.condition, 0) + 1
    assert by_condition == {"fog": 300, "rain": 200, "sand": 323, "snow": 204}
    assert sum(len(s.ground_truth) for s in samples) == 7846
    truncated = DAWN / "Snow" / "snow_storm-376.jpg"
    assert is_truncated_jpeg(truncated)
    assert load_image(truncated).shape[2] == 3
