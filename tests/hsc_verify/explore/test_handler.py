"""The explorer's HTTP API, without a browser (:mod:`hsc_verify.explore.handler`).

Oracles: ``hsc-verify simulate --json`` run as a subprocess (``/api/simulate``
is that object to the last digit, plus ``series`` and ``scene``);
:func:`hsc_verify.compute_map` (``/api/map`` has its values); the command
line's rules (a bad query is HTTP 400 with one line); interface.md (a failed
solve is one line, here HTTP 422; never a traceback).
"""

from __future__ import annotations

import json
import math
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from hsc_verify.api import simulate_json
from hsc_verify.config import load_config
from hsc_verify.explore.panel import PANEL
from hsc_verify.maps.conventions import CLASSES
from hsc_verify.maps.dataset import MAP_VARIABLES
from hsc_verify.maps.sweep import compute_map
from hsc_verify.solvers.registry import solver_names

from .conftest import POINTS, Running, get, point_query

#: The keys the API adds to the object of ``simulate --json``.
EXTRA_KEYS = ("series", "scene")


@pytest.mark.parametrize("point", POINTS, ids=lambda p: "-".join(p))
def test_simulate_equals_the_cli_json_to_the_last_digit(explorer: Running, cli_json: dict,
                                                        point: tuple[str, ...]) -> None:
    status, obj = get(explorer.url + "api/simulate?" + point_query(point))
    assert status == 200, obj
    expected = cli_json[point]
    got = {k: v for k, v in obj.items() if k not in EXTRA_KEYS}
    assert got == expected  # parsed JSON objects, every key and every digit
    assert list(got) == list(expected)  # in the same order
    assert "certified" in got


def test_the_series_and_the_scene(explorer: Running, cli_json: dict) -> None:
    status, obj = get(explorer.url + "api/simulate?" + point_query(POINTS[0]))
    assert status == 200
    s = obj["series"]
    n = len(s["t"])
    assert 400 <= n <= 1500 and s["of"] == 4500 and s["samples"] == n
    for k in ("X", "y", "tau_T", "theta_H", "theta_A", "r_L", "r_R"):
        assert len(s[k]) == n, k
    assert s["t"] == sorted(s["t"]) and s["t"][-1] == pytest.approx(9.0)
    for k in ("w_AR", "J_H", "J_A", "nash_gap", "kkt"):
        assert len(s[k]) == len(s["t_update"]), k
    assert max(abs(v) for v in s["tau_T"]) == obj["max_abs_tau_t"]  # no peak lost
    assert np.allclose(s["r_L"], -np.asarray(s["r_R"]))
    sc = obj["scene"]
    assert sc["interaction_class"] in CLASSES
    assert sc["obstacle"]["x0"] < sc["obstacle"]["x1"]
    assert sc["collision_zone"]["y1"] > sc["obstacle"]["y1"]
    _, ref = get(explorer.url + "api/simulate?" + point_query(POINTS[3]))
    assert ref["scene"]["policy_label"] == ref["policy_label"]
    assert "not deployable" in ref["policy_label"]


def test_a_two_point_run_is_simulate_json_with_that_driver(explorer: Running) -> None:
    """Through the worker processes: the object of a configuration built as ``--set`` builds it."""
    status, obj = get(explorer.url + "api/simulate?mode=assistive&w_hr=0.3&w_ar=0.7"
                      "&solver=daqp&driver.model=two_point&driver.lag=0.04"
                      "&perception.human.delay=0.02")
    assert status == 200, obj
    ref, _ = simulate_json(load_config(sets=["driver.model=two_point", "driver.lag=0.04",
                                             "perception.human.delay=0.02"]),
                           "assistive", 0.3, 0.7, "daqp")
    assert {k: v for k, v in obj.items() if k not in EXTRA_KEYS} == json.loads(json.dumps(ref))
    assert obj["driver"] == "two_point"
    assert obj["scene"]["driver_label"] == "two-point driver, lag 0.04 s, delay 0.02 s"


@pytest.mark.parametrize(("query", "line"), [
    ("mode=neutral&w_hr=2&w_ar=0.5", "w_hr = 2: must lie in [0, 1]"),
    ("mode=neutral&driver.model=replay", "driver.model = 'replay': needs a recording file"),
    ("mode=neutral&perception.human.delay=0.01",
     "perception.human.delay = 0.01: must be a whole number of mpc.dt = 0.02"),
    ("mode=neutral&plant.v_x=-1", "plant.v_x = -1: must be > 0"),
    ("mode=neutral&mpc.prediction=nonlinear&estimation.enabled=true",
     "mpc.prediction = 'nonlinear': is not combined with estimation.enabled = true"),
    ("mode=neutral&human.k=2", "'human.k': unknown parameter"),  # not a key of the panel
    ("mode=sport&w_hr=0.2&w_ar=0.5",
     "mode = 'sport': must be one of 'assistive', 'neutral', 'active_safety'"),
    ("mode=neutral&solver=bogus", "solver = 'bogus': must be one of 'exact', "),
    ("mode=neutral&plant=bicycle", "plant = 'bicycle': must be one of"),
    ("mode=neutral&policy=oracle", "policy = 'oracle': must be one of"),
    ("mode=neutral&x=1", "'x': unknown parameter"),
])
def test_bad_simulate_queries_are_400_with_one_line(explorer: Running, query: str,
                                                    line: str) -> None:
    status, obj = get(explorer.url + "api/simulate?" + query)
    assert status == 400
    assert set(obj) == {"error"} and obj["error"].startswith(line)
    assert "\n" not in obj["error"] and "Traceback" not in obj["error"]


@pytest.mark.parametrize(("query", "line"), [
    ("mode=neutral&grid=1", "grid = 1: must lie in [2, 401]"),
    ("mode=neutral&grid=500", "grid = 500: must lie in [2, 401]"),
    ("mode=neutral&grid=ten", "grid = 'ten': must be an integer"),
    ("mode=all&grid=11", "mode = 'all': must be one of"),
    ("grid=11", "mode: missing"),
])
def test_bad_map_queries_are_400_with_one_line(explorer: Running, query: str, line: str) -> None:
    for path in ("api/map?", "api/map/progress?"):
        status, obj = get(explorer.url + path + query)
        assert status == 400 and obj["error"].startswith(line) and "\n" not in obj["error"]


def test_failed_solve_is_422_with_one_line(failing_explorer: Running) -> None:
    status, obj = get(failing_explorer.url
                      + "api/simulate?mode=neutral&w_hr=0.3&w_ar=0.6&solver=cgmres")
    assert status == 422
    assert obj["error"].startswith("cgmres failed at update 1: ")
    assert "\n" not in obj["error"] and "Traceback" not in obj["error"]
    status, ok = get(failing_explorer.url + "api/simulate?mode=neutral&w_hr=0.3&w_ar=0.6")
    assert status == 200 and ok["solver"] == "exact"  # the server keeps serving


def test_eight_concurrent_requests_are_all_answered(explorer: Running) -> None:
    queries = [f"mode=neutral&w_hr={0.1 * i:g}&w_ar={1 - 0.1 * i:g}" for i in range(8)]

    def one(q: str) -> tuple[int, dict]:
        return get(explorer.url + "api/simulate?" + q)

    t0 = time.perf_counter()
    with ThreadPoolExecutor(8) as ex:
        answers = list(ex.map(one, queries))
    wall = time.perf_counter() - t0
    assert [s for s, _ in answers] == [200] * 8
    assert [a["w_hr"] for _, a in answers] == [float(f"{0.1 * i:g}") for i in range(8)]
    assert wall < 30


def test_map_has_the_values_of_compute_map(explorer: Running) -> None:
    status, m = get(explorer.url + "api/map?mode=assistive&grid=3")
    assert status == 200, m
    ds = compute_map(load_config(), ["assistive"], 3, backend="sequential")
    assert m["w_HR"] == ds["w_HR"].values.tolist() and m["w_AR"] == ds["w_AR"].values.tolist()
    for name in MAP_VARIABLES:
        ref = ds[name].sel(mode="assistive").values.tolist()
        got = m["variables"][name]
        if name == "collision":
            assert got == ref
        else:
            assert [[None if (isinstance(x, float) and math.isnan(x)) else x for x in row]
                    for row in ref] == got, name
    assert m["class"] == ds["interaction_class"].values.tolist()
    assert m["classes"] == list(CLASSES)
    status, p = get(explorer.url + "api/map/progress?mode=assistive&grid=3")
    assert status == 200 and p["state"] == "done" and p["done"] == p["total"] == 5


def test_map_progress_while_computing(explorer: Running) -> None:
    url = explorer.url + "api/map/progress?mode=active_safety&grid=7"
    assert get(url)[1]["state"] == "idle"
    with ThreadPoolExecutor(1) as ex:
        fut = ex.submit(get, explorer.url + "api/map?mode=active_safety&grid=7")
        seen = set()
        while not fut.done():
            p = get(url)[1]
            seen.add(p["state"])
            assert 0 <= p["done"] <= p["total"] == 25
            time.sleep(0.05)
        status, m = fut.result()
    assert status == 200 and m["grid"] == 7 and len(m["variables"]["J_coop"]) == 7
    assert "running" in seen or "done" in seen
    assert get(url)[1]["state"] == "done"


def test_page_static_files_and_info(explorer: Running) -> None:
    with urllib.request.urlopen(explorer.url, timeout=30) as r:
        html = r.read().decode()
        assert r.headers["Content-Type"].startswith("text/html")
    assert '<script id="plotly-js" src="/static/plotly.min.js" async>' in html  # not blocking
    assert "/static/app.js" in html
    assert "http://" not in html and "https://" not in html  # nothing from the network
    for path, needle in (("static/app.js", "/api/simulate"), ("static/style.css", ".error"),
                         ("static/plotly.min.js", "window.Plotly")):
        with urllib.request.urlopen(explorer.url + path, timeout=30) as r:
            assert r.status == 200
            body = r.read()
            assert needle.encode() in body[-2000:] if path.endswith("plotly.min.js") \
                else needle.encode() in body
    status, info = get(explorer.url + "api/info")
    assert status == 200
    assert [s["name"] for s in info["solvers"]] == list(solver_names())
    preds = {s["name"]: s["predictions"] for s in info["solvers"]}
    assert preds["exact"] == ["linear"] and preds["newton"] == ["nonlinear"]
    assert preds["ibr"] == preds["cgmres"] == ["linear", "nonlinear"]
    assert info["plants"] == ["linear", "nonlinear"]
    names = [p["name"] for p in info["policies"]]
    assert names == ["fixed", "rule", "ddpg", "bisection", "infer", "clairvoyant", "switch",
                     "robust"]
    assert [f["key"] for f in info["panel"]] == [pk.key for pk in PANEL]
    clair = info["policies"][names.index("clairvoyant")]
    assert clair["reference"] and "not deployable" in clair["label"]
    status, obj = get(explorer.url + "nope")
    assert status == 404 and obj["error"] == "not found: /nope"


def test_post_is_refused_in_one_line(explorer: Running) -> None:
    req = urllib.request.Request(explorer.url + "api/simulate", data=b"x", method="POST")
    try:
        urllib.request.urlopen(req, timeout=30)
    except urllib.error.HTTPError as exc:
        assert exc.code == 405
        assert json.loads(exc.read())["error"] == "method POST not allowed (GET only)"
    else:
        raise AssertionError("POST was accepted")


def test_a_foreign_host_header_is_403_with_one_line(explorer: Running) -> None:
    """DNS rebinding: a page of another site reaching 127.0.0.1 carries its own Host."""
    req = urllib.request.Request(explorer.url + "api/info", headers={"Host": "evil.example:80"})
    with pytest.raises(urllib.error.HTTPError) as ei:
        urllib.request.urlopen(req, timeout=30)
    assert ei.value.code == 403
    line = json.loads(ei.value.read())["error"]
    assert "\n" not in line and "DNS rebinding" in line
    req = urllib.request.Request(explorer.url + "api/info", headers={"Host": "localhost"})
    with urllib.request.urlopen(req, timeout=30) as r:
        assert r.status == 200
