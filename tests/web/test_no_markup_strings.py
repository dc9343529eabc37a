"""The web map hands Leaflet elements, never strings: a tooltip, popup or marker given a
string renders it as HTML, so a node named `<b>a</b>` came out bold (and worse would, but
for the Content-Security-Policy). A lint over web/src, no browser needed.

Before the fix it found three: the replanned waterway's tooltip in lake.js, the lake-study
tooltips in views/studies.js, the boat's icon in views/live.js.
"""

from __future__ import annotations

import re
from pathlib import Path

SOURCES = Path(__file__).resolve().parents[2] / "web" / "src"

# What each call's argument (or the icon's `html:`) may start with: an element built by
# `h(...)` / `svg(...)`, or a function that builds one when Leaflet asks.
ELEMENT = r"(?:h\(|svg\(|\(\)\s*=>)"
CALLS = re.compile(
    r"\.(bindTooltip|bindPopup|setTooltipContent|setPopupContent)\((?!\s*" + ELEMENT + ")"
)
HTML = re.compile(r"\bhtml:(?!\s*" + ELEMENT + ")")


def _offences(root: Path = SOURCES) -> list[str]:
    found = []
    for path in sorted(root.rglob("*.js")):
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for pattern in (CALLS, HTML):
                if pattern.search(line):
                    found.append(f"{path.relative_to(root)}:{number}: {line.strip()[:100]}")
    return found


def test_no_tooltip_popup_or_icon_is_given_a_string():
    assert _offences() == []


def test_the_lint_sees_a_string_handed_to_leaflet(tmp_path):
    """The lint itself: each kind of offence is found, each safe form passes."""
    lines = [
        "line.bindTooltip(`${p.u}–${p.v}`);",
        "marker.bindPopup(name);",
        "L.divIcon({ html: `<b>${id}</b>` });",
        'line.bindTooltip(h("span", {}, `${p.u}`), { sticky: true });',
        'marker.bindPopup(() => h("div", {}, name));',
        'L.divIcon({ className: "", html: h("div", {}, id) });',
    ]
    (tmp_path / "bad.js").write_text("\n".join(lines), encoding="utf-8")
    assert [o.split(":")[1] for o in _offences(tmp_path)] == ["1", "2", "3"]
