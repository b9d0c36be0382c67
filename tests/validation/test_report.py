import json

import numpy as np

from stewart.validation.report import Section, Table, clean_for_json, write_report


def test_report_writes_page_and_summary(tmp_path):
    page = write_report(tmp_path, "T <&>", [Section(
        "S", paragraphs=["a < b"], tables=[Table(["k", "v"], [["x", 1.5], ["nan", np.nan]])],
        images=["p.png"])], {"x": np.float64(2.0), "bad": float("nan"), "arr": np.arange(3)})
    text = page.read_text()
    assert "T &lt;&amp;&gt;" in text and "a &lt; b" in text and "p.png" in text
    assert "n/a" in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary == {"x": 2.0, "bad": None, "arr": [0, 1, 2]}


def test_clean_for_json_recurses():
    assert clean_for_json({"a": [1.0, float("inf"), {"b": float("nan")}]}) == {
        "a": [1.0, None, {"b": None}]}
