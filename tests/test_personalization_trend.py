"""scripts/personalization_trend.py (the Table 3b trend) runs end to end on its CI size."""
import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parents[1] / "scripts" / "personalization_trend.py"


@pytest.mark.skipif(not Path("/usr/bin/flite").exists(), reason="the held-out voice is flite's awb")
def test_tiny_trend_table(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("personalization_trend", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--out", str(tmp_path), "--tiny", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["model"] for r in rows] == ["generalised", "personalised 3.5 s"]
    assert all(r["lipSyncMm"] > 0 and r["lveMm"] > 0 for r in rows)
    assert (tmp_path / "take_3.5s.usda").is_file() and (tmp_path / "model_3.5s" / "face.safetensors").is_file()
