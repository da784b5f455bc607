"""Property tests of issue 9: whatever a user feeds the loaders ends in a result or in one
MetacapError with a one-line message, never in another exception.

(a) any bytes written as a CSV file and read by ``load_law``, then ``features()`` of what loads;
(b) any scene document built from the scene schema with random keys and values, read by
    ``scene_from_dict`` (loading only: the solver is not run).
"""

import math
import warnings

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from metacap_sim import MetacapError, PVLaw, Scene, load_law, scene_from_dict
from metacap_sim.network.scene import REQUIRED, SCHEMA

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def one_line(err):
    assert isinstance(err, MetacapError), repr(err)
    assert "\n" not in str(err), str(err)


# ---------------------------------------------------------------------------- (a) CSV files
def chance(draw, percent):
    """True with about ``percent`` % probability (a window away from the bounds of the range,
    which Hypothesis favours)."""
    return 50 <= draw(st.integers(0, 199)) < 50 + 2 * percent


NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3),
    st.integers(-10**6, 10**6),
    st.sampled_from([0, 0.0, -0.0, 1e308, -1e308, 5e-324]),
)
GOOD_HEADERS = st.sampled_from(["dV_m3,P_Pa", "dV_mL,P_kPa", "dV [mL],P [kPa]",
                                "dV (uL),P (psi)", "volume_change_mL,pressure_kPa",
                                "dV_over_R3,P_over_mu", "P_kPa,dV_mL", "dV_mL,P_kPa,extra"])
BAD_HEADERS = st.one_of(st.sampled_from(["dV_ML,P_KPA", "dV_mL", "dV_mL,P_parsec", "x,y",
                                         "dV_over_R3,P_kPa", "", ",", "dV_mL,,P_kPa"]),
                        st.text(max_size=30))
META = st.one_of(
    st.tuples(st.sampled_from(["shear_modulus", "radius", "name", "source"]),
              st.one_of(st.text(max_size=12),
                        NUMBERS.map(str),
                        st.tuples(NUMBERS, st.sampled_from(["Pa", "kPa", "MPa", "mm", "m",
                                                            "cm", "mL", ""]))
                        .map(lambda t: f"{t[0]} {t[1]}"))),
    st.tuples(st.text(max_size=10), st.text(max_size=10)),
).map(lambda kv: f"# {kv[0]}: {kv[1]}")


@st.composite
def rows(draw, width):
    """Data rows: mostly a plausible law (dV increasing from 0, P(0) = 0), sometimes noise."""
    n = draw(st.integers(0, 25))
    if not chance(draw, 25):
        steps = draw(st.lists(st.floats(1e-3, 10.0), min_size=n, max_size=n))
        dv = [0.0] + [sum(steps[:k + 1]) for k in range(n)]
        p = [0.0] + draw(st.lists(st.floats(-100.0, 100.0), min_size=n, max_size=n))
        cells = [[repr(a), repr(b)] + ["1"] * (width - 2) for a, b in zip(dv, p)]
    else:
        cells = [[str(v) for v in draw(st.lists(NUMBERS, min_size=0, max_size=3))]
                 for _ in range(n)]
    sep = draw(st.sampled_from([";", "\t", " "])) if chance(draw, 10) else ","
    lines = [sep.join(c) for c in cells]
    if lines and chance(draw, 20):  # a damaged line
        k = draw(st.integers(0, len(lines) - 1))
        lines[k] = draw(st.one_of(st.text(max_size=20), st.just(""), st.just("# note"),
                                  st.just("1,2,3")))
    return lines


@st.composite
def csv_bytes(draw):
    """Bytes of a CSV file: mostly a comment-headed table, sometimes anything."""
    if chance(draw, 10):
        return draw(st.binary(max_size=300))
    header = draw(BAD_HEADERS if chance(draw, 20) else GOOD_HEADERS)
    meta = draw(st.lists(META, max_size=3))
    if "over" in header and not chance(draw, 30):
        meta += ["# shear_modulus: 0.5 MPa", "# radius: 30 mm"]
    lines = meta + [header] + draw(rows(header.count(",") + 1))
    text = (draw(st.sampled_from(["\r\n", "\r"])) if chance(draw, 20) else "\n").join(lines)
    encoding = draw(st.sampled_from(["utf-8-sig", "utf-16", "latin-1"])) \
        if chance(draw, 15) else "utf-8"
    data = text.encode(encoding, errors="replace")
    if chance(draw, 10):  # stray bytes
        k = draw(st.integers(0, len(data)))
        data = data[:k] + draw(st.binary(min_size=1, max_size=4)) + data[k:]
    return data


@SETTINGS
@given(data=csv_bytes())
def test_any_csv_file_loads_or_fails_in_one_line(tmp_path_factory, data):
    path = tmp_path_factory.getbasetemp() / "law.csv"
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            law = load_law(path)
        except Exception as err:  # noqa: BLE001 - the property: only MetacapError
            one_line(err)
            return
        assert isinstance(law, PVLaw)
        try:
            law.features()
        except Exception as err:  # noqa: BLE001
            one_line(err)


# ---------------------------------------------------------------------------- (b) scenes
# sensible values (low, high, unit) of each kind, around which the random ones are drawn
SENSIBLE = {"volume": (1.0, 200.0, "mL"), "pressure": (1.0, 100.0, "kPa"),
            "temperature": (250.0, 320.0, "K"), "mass_flow": (0.1, 5.0, "L/min"),
            "standard_flow": (0.1, 5.0, "L/min"),
            "conductance": (1e-3, 1.0, "dm3/(s*bar)"), "mass": (1.0, 20.0, "g"),
            "length": (1.0, 50.0, "mm"), "density": (500.0, 2000.0, "kg/m3"),
            "inertance": (10.0, 1e5, "Pa*s2/m3"), "damping": (0.0, 1e6, "Pa*s/m3"),
            "heat_transfer": (0.0, 1.0, "W/K"), "time": (0.1, 10.0, "s"),
            "number": (0.0, 1.5, "")}
UNITS = {"volume": ["L", "m3", "uL", "cc"], "pressure": ["Pa", "bar", "psi", "C"],
         "temperature": ["C", "degC"], "mass_flow": ["g/s", "kg/s", "sccm", "mL"],
         "standard_flow": ["g/s", "m3/s", "sccm", "mL"],
         "conductance": ["m3/(s*Pa)", "l/(s*bar)"], "mass": ["kg", "mg"], "length": ["m"],
         "density": ["g/cm3"], "time": ["ms", "min", "h"]}
TOML_NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-2**63, 2**63 - 1),
    st.sampled_from([0, -1, 1e300, -1e-300, 1e-9, 90, 0.5]),
)
WRONG = st.one_of(st.booleans(), st.lists(st.integers(), max_size=2),
                  st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
                  st.text(max_size=12))
LAWS = ["metacap_fig1", "swimmer_cap", "valve_cap", "thick_cap", "bending_actuator"]
BAD_LAWS = st.sampled_from(["metacap_fig", "", ".", "no/such.csv", "data"])
TEXTS = ["isothermal", "polytropic", "energy", "cubic", "pchip", "smoothing"]


@st.composite
def value_of(draw, kind):
    """A random TOML value for a schema key of ``kind``: mostly sensible, sometimes
    negative, zero, NaN, infinite, huge, of an odd unit or of a wrong type."""
    if chance(draw, 10):
        return draw(WRONG)
    if kind == "law":
        return draw(BAD_LAWS) if chance(draw, 10) else draw(st.sampled_from(LAWS))
    if kind == "text":
        return draw(st.text(max_size=10)) if chance(draw, 10) else draw(st.sampled_from(TEXTS))
    low, high, unit = SENSIBLE.get(kind, (0.0, 1.0, ""))
    number = draw(TOML_NUMBERS) if chance(draw, 20) else draw(st.floats(low, high))
    if chance(draw, 40):
        return number
    if chance(draw, 15):
        unit = draw(st.sampled_from(UNITS.get(kind, []) + ["parsec", "", " "]))
    return f"{number} {unit}"


@st.composite
def table(draw, ctype):
    """A component table of type ``ctype`` with a random subset of its schema's keys (the
    required ones usually), and sometimes a wrong type or an unknown key."""
    schema = SCHEMA[ctype]
    out = {"type": draw(WRONG) if chance(draw, 3) else ctype}
    for key, (kind, _, default) in schema.items():
        if not chance(draw, 5) if default is REQUIRED else chance(draw, 30):
            out[key] = draw(value_of(kind))
    if chance(draw, 5):
        out[draw(st.sampled_from(["volum", "law_name", "c", "extra"]))] = 1
    return out


@st.composite
def scene_document(draw):
    """A scene document: a chamber, a cap, up to three more components, their connections,
    the top-level keys; sometimes a bad connection, a missing component, an unknown key."""
    comps = {"chamber": draw(table("chamber")), "cap": draw(table("cap"))}
    conns = [{"from": "cap", "to": "chamber"}]
    kinds = st.sampled_from(["pump", "mass_flow", "supply", "co2_canister", "orifice",
                             "actuator"])
    for k, ctype in enumerate(draw(st.lists(kinds, max_size=3))):
        name = f"{ctype}{k}"
        comps[name] = draw(table(ctype))
        conns.append({"from": "chamber", "to": "ambient", "via": name} if ctype == "orifice"
                     else {"from": name, "to": "chamber"})
    if chance(draw, 5):
        conns[draw(st.integers(0, len(conns) - 1))] = draw(st.one_of(
            WRONG, st.just({"from": "cap", "to": "nowhere"}), st.just({"from": "chamber"})))
    if chance(draw, 3):
        del comps[draw(st.sampled_from(sorted(comps)))]
    doc = {"components": comps, "connections": conns}
    for key, strategy in (("name", st.text(max_size=8)), ("description", st.text(max_size=8)),
                          ("model", st.sampled_from(["hybrid", "inertial"])),
                          ("t1", value_of("time")), ("p0", value_of("pressure"))):
        if chance(draw, 50):
            doc[key] = draw(st.one_of(WRONG, st.just("inertia"))) if chance(draw, 5) \
                else draw(strategy)
    if "p0" in doc and chance(draw, 70):
        doc["p0"] = "101.325 kPa"
    if chance(draw, 3):
        doc["modle"] = "hybrid"
    return doc


def gripper(**changes):
    """The gripper scene document with ``changes`` ({"table.key" or "key": value})."""
    doc = {"components": {"pump": {"type": "pump", "free_flow": "1.5 L/min",
                                   "stall_pressure": "70 kPa"},
                          "chamber": {"type": "chamber", "volume": "90 mL"},
                          "cap": {"type": "cap", "law": "metacap_fig1"}},
           "connections": [{"from": "pump", "to": "chamber"}, {"from": "cap", "to": "chamber"}]}
    for path, value in changes.items():
        table, _, key = path.rpartition(".")
        (doc["components"][table] if table else doc)[key] = value
    return doc


@SETTINGS
@given(doc=scene_document())
# found by this test (issue 9): line breaks of a bad value copied into the message, a Python
# int too large for a float
@example(doc=gripper(model="a\nb"))
@example(doc=gripper(t1="a\nb"))
@example(doc=gripper(**{"chamber.type": "a\nb"}))
@example(doc=gripper(**{"cap.damping_ratio": "1\n mL"}))
@example(doc=gripper(**{"cap.law": "1\n mL"}))
@example(doc=gripper(**{"cap.interpolation": "a\nb"}))
@example(doc=gripper(p0=10**400))
@example(doc=gripper(**{"cap.damping_ratio": 10**400}))
def test_any_scene_document_loads_or_fails_in_one_line(doc):
    try:
        scene = scene_from_dict(doc)
    except Exception as err:  # noqa: BLE001 - the property: only MetacapError
        one_line(err)
        return
    assert isinstance(scene, Scene)
    prm = scene.parameters()
    assert all(isinstance(v, float) for v in prm.values())
    assert math.isfinite(prm["chamber.volume"]) and prm["chamber.volume"] > 0
