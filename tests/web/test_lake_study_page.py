"""A lake study from the web map, as a scientist runs one: start it, watch it go lake by lake,
read the Fig. 8 table, find the lakes on the map by their colour, open a lake's policy."""

from __future__ import annotations

import httpx

from tests.fixtures.browser import screenshot, settled, sign_in

# The map's colour for a lake by how much less PCCTP sails than the best baseline (m).
BINS = [(1000, "#00441b"), (300, "#238b45"), (100, "#74c476"), (1, "#c7e9c0"), (-1e18, "#9aa5b1")]


def _metres(m: float) -> str:
    """A distance as the page writes it (`metres` in web/src/dom.js)."""
    return f"{m / 1000:.2f} km" if m >= 1000 else f"{m:.0f} m"


def _colour(gain: float) -> str:
    return next(colour for low, colour in BINS if gain >= low)


def test_a_lake_study_from_the_form_to_a_lakes_policy(page, web_server):
    sign_in(page, web_server, "planner")
    page.click("#nav-studies")
    page.wait_for_selector("#new-lake-study")
    page.fill("#new-lake-study input[name=max_lakes]", "2")
    page.fill("#new-lake-study input[name=target_sets]", "2")
    page.fill("#new-lake-study input[name=max_targets]", "4")
    page.click("#new-lake-study button[type=submit]")
    page.wait_for_selector("#study-status .progress")  # the study shows its progress at once
    page.wait_for_selector("#study-status :text('2 of 2 (0 failed)')", timeout=240_000)
    page.wait_for_selector("#study-status :text('succeeded')", timeout=60_000)
    study_id = int(page.evaluate("location.hash").rsplit("/", 1)[1])
    headers = {"Authorization": f"Bearer {web_server.tokens['viewer']}"}
    study = httpx.get(f"{web_server.url}/v1/lake-studies/{study_id}", headers=headers).json()

    # The table says what the API says: a row per number of targets, PCCTP's regret first.
    rows = page.locator("#fig8 tr").all_inner_texts()[1:]
    assert [r.split()[0] for r in rows] == ["2", "4"]
    for i, expected in enumerate(study["summary"]["by_targets"]):
        assert f"({expected['instances']})" in rows[i]
        cell = page.locator("#fig8 tr").nth(i + 1).locator("td").nth(1)
        assert cell.inner_text() == _metres(expected["pcctp_mean_regret_m"])
    assert page.locator("#study-chart").bounding_box()["height"] > 100

    # Each lake is a dot in the colour of its gain; a person sees that colour on the map.
    dots = page.locator("path.study-lake")
    assert dots.count() == 2
    shot = settled(page)
    for i, lake in enumerate(study["lakes"]):
        assert dots.nth(i).get_attribute("fill") == _colour(lake["gain_m"])
        box = dots.nth(i).bounding_box()
        centre = (int(box["x"] + box["width"] / 2), int(box["y"] + box["height"] / 2))
        seen = shot.getpixel(centre)
        assert isinstance(seen, tuple)
        wanted = _colour(lake["gain_m"]).lstrip("#")
        assert all(abs(a - int(wanted[2 * k : 2 * k + 2], 16)) < 40 for k, a in enumerate(seen))
    screenshot(page, "lake-study")

    # Zoomed out past the world's edge, the offline base still loads (it once asked for
    # longitudes beyond 180 and was refused).
    with page.expect_response(lambda r: "/v1/basemap/lakes" in r.url) as basemap:
        page.evaluate("window.voyageur.lakeMap.map.setZoom(1)")
    assert basemap.value.status == 200

    # Click a lake: its target sets; open one's policy on its lake graph and water.
    page.click("#study-lakes a:text('Berg Lakes')")
    page.wait_for_selector("#study-lake a.open-policy")
    berg = study["lakes"][0]
    page.locator("#study-lake a.open-policy").nth(1).click()
    page.wait_for_selector("#crumbs a:text('Policy')")
    assert f"Lake study {study_id}" in page.inner_text("#crumbs")
    travel = berg["sets"][1]["pcctp_cost_m"] / 1000
    page.wait_for_selector(f"#panel :text('{travel:.2f} km')")
    page.wait_for_function(
        "() => { const i = document.querySelector('img.overlay-water');"
        " return i && i.complete && i.naturalWidth > 0; }"
    )
    screenshot(page, "lake-study-policy")
    assert page.errors == [], page.errors
