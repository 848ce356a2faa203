"""The quality-JSON reader of seed_sed."""
import json
import math

import pytest

from cadenet_training import seed


def test_the_quality_json_reader_takes_the_documented_forms(tmp_path):
    path = tmp_path / "cape.json"
    path.write_text(json.dumps({"per_image": [
        {"image": "Fog/foggy-001.jpg", "delta_f1": 0.1, "filter": "dark_channel_dehaze", "parameters": {"alpha": 0.7}},
        {"name": "rain_storm-001.jpg", "delta_f1": -0.2, "confidence_delta": 0.01},
        {"image": "no_delta.jpg"}]}))
    records = seed.read_quality_json(path)
    assert set(records) == {"foggy-001.jpg", "rain_storm-001.jpg"}
    assert records["foggy-001.jpg"]["filter_name"] == "dark_channel_dehaze"
    assert records["foggy-001.jpg"]["filter_parameters"] == {"alpha": 0.7}
    assert records["rain_storm-001.jpg"]["confidence_delta"] == pytest.approx(0.01)
    assert math.isnan(records["foggy-001.jpg"]["severity"])
    path.write_text(json.dumps({"nothing": 1}))
    with pytest.raises(ValueError, match="per-image records"):
        seed.read_quality_json(path)
