"""Each operator command's lifecycle on the live page: sent, then applied once the boat's
state acknowledges it, or "not confirmed" in red. Every command was once answered "sent (#N)"
whatever the boat did, and a boat that never fetched it looked the same (issue 42, 10)."""

from __future__ import annotations

import datetime as dt

from tests.fixtures.browser import api_client, planned_execution, screenshot, sign_in


def _state(seq: int, lon: float, lat: float, **extra) -> dict:
    now = dt.datetime.now(dt.UTC).isoformat()
    return {"seq": seq, "time_utc": now, "lon": lon, "lat": lat, **extra}


def _two_nodes(name: str, lon: float, lat: float) -> dict:
    """A start and one target 200 m away on the synthetic lake."""
    return {
        "name": name,
        "nodes": [
            {"id": "home", "lon": lon, "lat": lat},
            {"id": "far", "lon": lon + 0.002, "lat": lat + 0.001},
        ],
        "edges": [{"u": "home", "v": "far", "cost": 200}],
        "start": "home",
        "targets": ["far"],
    }


def test_a_command_shows_sent_then_applied_or_not_confirmed(page, web_server, synthetic_lake):
    lon, lat = synthetic_lake.truth["start"]
    _policy, execution = planned_execution(web_server, _two_nodes("commands", lon, lat))
    states = f"/v1/executions/{execution}/states"
    with api_client(web_server, "boat") as boat:
        assert boat.post(states, json={"states": [_state(0, lon, lat)]}).status_code == 200
        page.clock.install()  # the page's clock: its 10 s deadline passes when the test says
        sign_in(page, web_server, "operator")
        page.goto(f"{web_server.url}/map/#/executions/{execution}")
        page.wait_for_selector("#operator button")

        page.click("#operator button:text('Pause')")
        line = page.locator("#commands .command").first
        line.wait_for()
        assert line.get_attribute("data-status") == "sent"
        pause_id = int(line.get_attribute("data-command") or 0)
        assert "sent, waiting for the boat" in line.inner_text()

        # The boat applies it and says so in its next state.
        ack = _state(1, lon, lat, mode="paused", last_command_id=pause_id)
        assert boat.post(states, json={"states": [ack]}).status_code == 200
        page.wait_for_selector(
            f"#commands .command[data-command='{pause_id}'][data-status=applied]"
        )

        page.click("#operator button:text('Resume')")  # a boat that never answers this one
        page.wait_for_selector("#commands .command[data-status=sent]")
        page.clock.fast_forward(11_000)
        late = page.locator("#commands .command[data-status=unconfirmed]")
        late.wait_for()
        assert "resume" in late.inner_text() and "not confirmed by the boat after 10 s" in (
            late.inner_text()
        )
        assert "error" in (late.get_attribute("class") or "")
        assert (
            page.locator(f"#commands .command[data-command='{pause_id}']").get_attribute(
                "data-status"
            )
            == "applied"
        )
        screenshot(page, "live-command-lifecycle")


def test_the_page_says_how_long_the_boat_has_been_quiet(page, web_server, synthetic_lake):
    """45 s after the boat process was killed the page still showed a green "live" (its own
    link to the server) and nothing else (issue 42, finding 11)."""
    lon, lat = synthetic_lake.truth["start"]
    _policy, execution = planned_execution(web_server, _two_nodes("a quiet boat", lon, lat))
    states = f"/v1/executions/{execution}/states"
    with api_client(web_server, "boat") as boat:
        page.clock.install()
        sign_in(page, web_server, "viewer")
        page.goto(f"{web_server.url}/map/#/executions/{execution}")
        page.wait_for_selector("#heard:text('nothing yet')")
        assert boat.post(states, json={"states": [_state(0, lon, lat)]}).status_code == 200
        page.wait_for_selector("#heard[data-level=fresh]")
        page.clock.fast_forward(6_000)
        page.wait_for_selector("#heard[data-level=quiet]")
        assert page.inner_text("#heard").startswith("no word from the boat for 6 s")
        page.clock.fast_forward(40_000)
        page.wait_for_selector("#heard[data-level=silent]")
        assert page.inner_text("#heard") == "no word from the boat for 46 s"
        assert "live" in page.inner_text("#link"), "the page's own link is another matter"
        screenshot(page, "live-boat-silent")
        assert boat.post(states, json={"states": [_state(1, lon, lat)]}).status_code == 200
        page.wait_for_selector("#heard[data-level=fresh]")
