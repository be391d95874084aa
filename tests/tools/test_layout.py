"""The package layering, from the imports (tools.layout): gs_core at the bottom, the wire
package above it, the bridge and the simulated vehicle side by side (never importing each
other), tools on top; and docs/layout.md is what the tool writes."""
from __future__ import annotations

import textwrap

import pytest

from tools import layout as L


@pytest.fixture(scope="module")
def lay():
    return L.scan()


def test_the_committed_layout_doc_is_the_tools_output(lay):
    assert (L.ROOT / L.DOC).read_text(encoding="utf-8") == L.render(lay), \
        "docs/layout.md is stale: run python -m tools.layout --write"


def test_no_package_imports_its_own_or_a_higher_layer(lay):
    assert L.violations(lay) == []
    assert dict(lay.deps.get("gs_core", {})) == {}                      # pure
    assert set(lay.deps["mavwire"]) == {"gs_core"}
    assert lay.deps["mavwire"]["gs_core"] == {"gs_core.angles"}        # the one angle wrap
    assert "mavbridge" not in lay.deps["sim"]                           # the vehicle is independent
    assert "sim" not in lay.deps["mavbridge"]                           # the bridge flies it over the wire
    assert {"mavwire", "gs_core"} <= set(lay.deps["sim"]) & set(lay.deps["mavbridge"])
    assert not any("tools" in d for p, d in lay.deps.items() if p != "tools")   # tools on top
    assert "pymavlink" not in lay.third_party["gs_core"]


def test_a_broken_layer_is_reported(tmp_path):
    """Real files, real ast: upward and sideways imports (absolute, relative, lazy) are found."""
    files = {
        "gs_core/__init__.py": "",
        "gs_core/angles.py": "",
        "gs_core/model.py": "def f():\n    from mavbridge import link\n",
        "mavwire/__init__.py": "",
        "mavwire/frames.py": "from gs_core import angles\n",
        "mavbridge/__init__.py": "",
        "mavbridge/link.py": "from mavwire.frames import x\nfrom . import telemetry\n",
        "sim/__init__.py": "",
        "sim/vehicle/__init__.py": "",
        "sim/vehicle/link.py": "import mavbridge.link\nfrom ..plant import Plant\n",
        "tools/__init__.py": "",
    }
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    lay = L.scan(tmp_path)
    assert L.violations(lay) == ["gs_core -> mavbridge (mavbridge.link)",
                                 "sim -> mavbridge (mavbridge.link)"]
    assert lay.deps["mavwire"]["gs_core"] == {"gs_core.angles"}
    assert "sim" not in lay.deps.get("sim", {})    # relative imports stay inside the package
