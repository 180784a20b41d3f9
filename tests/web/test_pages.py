"""The operator's pages, through the real server: result, downloads, report, history, a tool's regrinds."""
from __future__ import annotations

import json

from tests.web.conftest import TOOL


def test_the_root_sends_the_operator_to_the_machine_page(client):
    r = client.get("/", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/machine"
    page = client.get("/machine")
    assert page.status_code == 200 and "IDLE" in page.text.upper() and "/static/live.js" in page.text
    assert client.get("/static/live.js").status_code == 200  # shipped in the package, nothing from outside
    assert "http://" not in page.text and "https://" not in page.text


def test_the_result_page_shows_the_tool_the_teeth_the_wear_and_the_strategy(served, client):
    name = served.names[1]
    html = client.get(f"/results/{name}").text
    assert "11.960 mm" in html  # diameter
    assert "the clearance face is short" in html  # the warning, in its words
    assert "The NC grinds <b>min removal</b> (the family&#39;s default)" in html
    assert "44.0–46.0" in html  # tooth 1's chipped zone
    assert "EMU-0001" in html and "scanhead 0.1.0" in html  # the head and software it was measured with
    assert f'href="/history/tool/{TOOL}"' in html
    assert f"/results/{name}/plots/edges_unrolled.png" in html
    png = client.get(f"/results/{name}/plots/edges_unrolled.png")
    assert png.status_code == 200 and png.content.startswith(b"\x89PNG")


def test_result_downloads_json_ply_and_a_printable_report(served, client):
    name = served.names[0]
    r = client.get(f"/results/{name}/result.json")
    assert r.status_code == 200 and json.loads(r.content)["tool"]["diameter_mm"] == 12.0
    assert "attachment" in r.headers["content-disposition"]
    ply = client.get(f"/results/{name}/cloud.ply")
    assert ply.status_code == 200 and ply.content.startswith(b"ply\n")
    report = client.get(f"/results/{name}/report")
    assert report.status_code == 200 and "Tool measurement report" in report.text and "print.css" in report.text


def test_names_that_are_not_results_are_not_found(served, client):
    for path in ("/results/..%2F..%2Fetc%2Fpasswd", "/results/nope", f"/results/{served.names[2]}",
                 f"/results/{served.names[0]}/plots/..%2F..%2Fx.png", "/results/a b/result.json"):
        assert client.get(path).status_code == 404, path


def test_history_is_searchable_by_tool_family_and_date(served, client):
    assert "4 scan(s)" in client.get("/history", params={"family": "TIN"}).text
    assert "3 scan(s)" in client.get("/history", params={"tool": "t-47"}).text
    assert "1 scan(s)" in client.get("/history", params={"tool": "T-9"}).text
    dated = client.get("/history", params={"since": "2025-07-01", "until": "2025-08-01"}).text
    assert "2 scan(s)" in dated  # 2025-07-02 and 2025-08-01 (the last day counts whole)
    assert client.get("/history", params={"since": "yesterday"}).status_code == 400


def test_a_tools_history_plots_diameter_runout_and_wear_over_its_regrinds(served, client):
    html = client.get(f"/history/tool/{TOOL}").text
    assert "2 finished scan(s)" in html and "11.960" in html and "12.000" in html
    png = client.get(f"/history/tool/{TOOL}/plot.png")
    assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
    assert client.get("/history/tool/never-scanned/plot.png").status_code == 404
