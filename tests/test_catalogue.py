"""Component catalogue: shipped tables, validation messages, lookup, user rows."""

import re
import shutil

import pandas as pd
import pytest

from hybriddesign.models.constants import GRAVITY
from hybriddesign.sizing.catalogue import DATA_DIR, SCHEMA, CatalogueError, load_catalogue

TARGETS = {"engines": 10, "generators": 10, "batteries": 15, "propulsors": 60, "converters": 3}


@pytest.fixture(scope="module")
def cat():
    return load_catalogue()


def _row(cat, table, name):
    """One shipped row as a one-row text DataFrame, ready to be edited and fed back."""
    return cat.get(table, name).to_frame().T.astype(object).where(lambda d: d.notna(), "")


def test_shipped_catalogue_meets_row_targets(cat):
    for table, minimum in TARGETS.items():
        assert len(cat.table(table)) >= minimum, table
    assert set(cat.tables) == set(SCHEMA)


def test_columns_follow_schema_and_types(cat):
    for name, schema in SCHEMA.items():
        df = cat.table(name)
        assert list(df.columns) == list(schema)
        for col, spec in schema.items():
            if spec.dtype != "str" and spec.required:
                assert df[col].notna().all(), (name, col)


def test_thesis_hardware_is_in_the_catalogue(cat):
    gen = cat.get("generators", "Maytech MTO6374-170-HA-C")
    assert gen.kv_rpm_per_v == 169.8 and gen.resistance_ohm == 0.04068 and gen.mass_kg == 0.83
    assert (gen.max_current_a, gen.continuous_current_a, gen.no_load_current_a) == (65, 60, 1.5)
    eng = cat.get("engines", "Zenoah G320RC")
    assert eng.max_power_w == 2400 and eng.max_torque_nm == 2.0
    dcdc = cat.get("converters", "AP-D5830A")
    assert (dcdc.input_voltage_min_v, dcdc.input_voltage_max_v, dcdc.max_power_w) == (20, 70, 800)
    thesis_rows = [t for t in cat.tables.values() for s in t["source"] if s.startswith("thesis")]
    assert len(thesis_rows) >= 5


def test_thesis_engine_bsfc_from_its_fuel_flow(cat):
    """30 ml/min of gasoline (0.74 kg/l) at 1980 W shaft power (thesis sec. 6.2.1)."""
    bsfc = 30e-3 * 60 * 0.74 * 1e3 / 1.98
    assert cat.get("engines", "Zenoah G320RC").bsfc_g_per_kwh == pytest.approx(bsfc, abs=0.5)


def test_engine_speeds_are_quoted_in_the_source_or_marked_derived(cat):
    e = cat.table("engines")
    for row in e[e.max_power_speed_rpm.notna()].itertuples():
        quoted = f"{row.max_power_speed_rpm:g} rpm" in row.source
        assert quoted or "max_power_speed_rpm:" in row.derived, row.name
    assert "max_power_speed_rpm:" in cat.get("engines", "RCGF 60 Twin").derived
    assert cat.get("engines", "RCV DF70").bsfc_g_per_kwh == 316.2  # the source's BSFC_min, see its notes


def test_propulsor_curves_increase_and_span_17_to_35_inch(cat):
    p = cat.table("propulsors")
    for kind, unit in (("input_power", "w"), ("thrust", "n")):
        cols = [f"{kind}_{pct}pct_{unit}" for pct in ("50", "75", "100")]
        assert (p[cols].diff(axis=1).iloc[:, 1:] > 0).all().all()
    assert p.prop_diameter_in.min() == 17 and p.prop_diameter_in.max() == 35.5


def test_transcription_typos_were_resolved(cat):
    fixed = cat.get("propulsors", "KDE8218XF-120 + KDE-CF305-DP @ 38.5 V")
    assert fixed.thrust_75pct_n == pytest.approx(9870e-3 * GRAVITY, abs=1e-3)
    assert cat.get("propulsors", "T-Motor MN5208-KV340 + T-Motor P17x5.8 @ 24 V").input_power_75pct_w == 349.4
    assert "KDE7215XF-135 + KDE-CF275-DP @ 38.5 V" not in cat.names("propulsors")


def test_tmotor_18_inch_sets_from_the_maker_tables(cat):
    """T-Motor MN5008 KV340 + P18x6.1 at 22.2 V: 1541 g / 162 W at 50 %, 4215 g / 754 W at 100 %."""
    row = cat.get("propulsors", "T-Motor MN5008-KV340 + T-Motor P18x6.1 @ 22.2 V")
    assert row.thrust_50pct_n == pytest.approx(1541e-3 * GRAVITY, abs=1e-3) and row.input_power_50pct_w == 162
    assert row.thrust_100pct_n == pytest.approx(4215e-3 * GRAVITY, abs=1e-3) and row.input_power_100pct_w == 754
    assert row.mass_kg == pytest.approx(0.135 + 0.0315) and row.reliability == "C"
    assert "max_current_a: current at the 100 % test point" in row.derived


def test_every_product_table_has_an_optional_positive_price(cat):
    for table, schema in SCHEMA.items():
        if table != "fuels":
            assert not schema["price_usd"].required and schema["price_usd"].lo_open, table
    assert "price" not in SCHEMA["batteries"]


def test_battery_prices_converted_at_the_stated_rates(cat):
    """CHF / 0.8089 (USD/CHF) and EUR x 0.9247 / 0.8089 (EUR/CHF), 2026-06-22; published text kept in notes."""
    b = cat.table("batteries")
    priced = b[b.price_usd.notna()]
    assert len(priced) == 9
    for row in priced.itertuples():
        currency, amount = re.search(r"price as published: (CHF|EUR) ([\d.]+)", row.notes).groups()
        usd = float(amount) * (0.9247 if currency == "EUR" else 1.0) / 0.8089
        assert row.price_usd == pytest.approx(usd, abs=0.006), row.name
        assert "price_usd:" in row.derived and "2026-06-22" in row.derived
    assert not b[b.price_usd.isna()].notes.str.contains("price as published").any()


def test_describe_counts_rows_and_grades(cat):
    d = cat.describe()
    assert (d["rows"] == d[["A", "B", "C", "D"]].sum(axis=1)).all()
    assert d.loc["propulsors", "rows"] == len(cat.table("propulsors"))


def test_unknown_name_lists_closest_matches(cat):
    with pytest.raises(KeyError, match=r"closest matches: \['Zenoah G320RC'"):
        cat.get("engines", "Zenoah G320")
    with pytest.raises(KeyError, match="generators"):
        cat.table("generator")


def test_extra_rows_are_appended_and_typed(cat):
    row = _row(cat, "batteries", "Tattu 16000mAh 6S 15C (TA-15C-16000-6S1P)")
    row["name"], row["capacity_mah"] = "my 6S 20000", "20000"
    ext = load_catalogue(extra={"batteries": row})
    assert ext.names("batteries")[-1] == "my 6S 20000"
    assert len(ext.table("batteries")) == len(cat.table("batteries")) + 1
    assert ext.get("batteries", "my 6S 20000").capacity_mah == 20000.0


def test_extra_rows_from_a_csv_file(cat, tmp_path):
    row = _row(cat, "engines", "3W-28i")
    row["name"] = "3W-28i (bench copy)"
    path = tmp_path / "engines.csv"
    row.to_csv(path, index=False)
    assert "3W-28i (bench copy)" in load_catalogue(extra={"engines": path}).names("engines")


@pytest.mark.parametrize(
    "column, value, expected",
    [
        ("mass_kg", "", r"column 'mass_kg': missing required figure"),
        ("mass_kg", "-0.2", r"column 'mass_kg': -0.2 is out of range; expected number in \(0, 50\]"),
        ("kv_rpm_per_v", "0", r"column 'kv_rpm_per_v': 0 is out of range; expected number in \(0, 2000\]"),
        ("resistance_ohm", "low", r"column 'resistance_ohm': 'low' is not a number"),
        ("pole_pairs", "3.5", r"column 'pole_pairs': 3.5 is not an integer"),
        ("reliability", "E", r"column 'reliability': 'E' is not one of"),
    ],
)
def test_bad_cell_names_file_row_and_column(cat, tmp_path, column, value, expected):
    row = _row(cat, "generators", "KDE8218XF-120")
    row["name"], row[column] = "bad machine", value
    path = tmp_path / "gens.csv"
    pd.concat([row, row.assign(name="good copy", **{column: cat.get("generators", "KDE8218XF-120")[column]})]).to_csv(
        path, index=False
    )
    with pytest.raises(CatalogueError) as err:
        load_catalogue(extra={"generators": path})
    msg = str(err.value)
    assert f"{path}: row 1 ('bad machine'), " in msg
    assert re.search(expected, msg)
    assert "row 2" not in msg


def test_efficiency_above_one_is_rejected(cat):
    row = _row(cat, "converters", "AP-D5830A").assign(name="perfect buck", efficiency="1.02")
    with pytest.raises(CatalogueError, match=r"row 1 \('perfect buck'\), column 'efficiency': 1.02 is out of range"):
        load_catalogue(extra={"converters": row})


def test_non_monotone_curve_is_rejected(cat):
    row = _row(cat, "propulsors", "KDE8218XF-120 + KDE-CF305-DP @ 38.5 V")
    row["name"], row["thrust_75pct_n"] = "typo set", "0.0968"
    with pytest.raises(CatalogueError, match=r"'typo set'\), column 'thrust_75pct_n': 0.0968 must be greater than 'thrust_50pct_n'"):
        load_catalogue(extra={"propulsors": row})


def test_prop_diameter_outside_17_to_35_5_inch(cat):
    row = _row(cat, "propulsors", "T-Motor MN4014-KV330 + T-Motor P17x5.8 @ 22.2 V").assign(name="small", prop_diameter_in="15")
    with pytest.raises(CatalogueError, match=r"column 'prop_diameter_in': 15 is out of range; expected number in \[17, 35.5\]"):
        load_catalogue(extra={"propulsors": row})


def test_duplicate_name_names_both_places(cat):
    row = _row(cat, "engines", "3W-28i")
    with pytest.raises(CatalogueError, match=r"extra rows for table 'engines': row 1 \('3W-28i'\), column 'name': duplicate name \(also .*engines.csv row \d+\)"):
        load_catalogue(extra={"engines": row})


def test_missing_and_unknown_columns(cat):
    row = _row(cat, "fuels", "gasoline").assign(name="ethanol")
    with pytest.raises(CatalogueError, match=r"missing required column\(s\) \['density_kg_per_m3'\]"):
        load_catalogue(extra={"fuels": row.drop(columns="density_kg_per_m3")})
    with pytest.raises(CatalogueError, match=r"unknown column\(s\) \['mass_g'\]"):
        load_catalogue(extra={"fuels": row.assign(mass_g="1")})
    with pytest.raises(CatalogueError, match=r"unknown catalogue table 'engine'; closest matches: \['engines'"):
        load_catalogue(extra={"engine": row})


def test_broken_shipped_file_is_reported_with_its_path(cat, tmp_path):
    for f in DATA_DIR.glob("*.csv"):
        shutil.copy(f, tmp_path / f.name)
    text = (tmp_path / "frames.csv").read_text().replace(",6,", ",two,", 1)
    (tmp_path / "frames.csv").write_text(text)
    with pytest.raises(CatalogueError, match=rf"{re.escape(str(tmp_path / 'frames.csv'))}: row 1 \('Tarot 680 Pro'\), column 'rotors'"):
        load_catalogue(directory=tmp_path)


def _outside(spec):
    """Values just outside a numeric column's range (the bound itself where it is open)."""
    step = 1 if spec.dtype == "int" else 1e-6 * (abs(spec.lo or 0) + 1)
    values = []
    if spec.lo is not None:
        values.append(spec.lo if spec.lo_open else spec.lo - step)
    if spec.hi is not None:
        values.append(spec.hi + (1 if spec.dtype == "int" else 1e-6 * (abs(spec.hi) + 1)))
    return values


@pytest.mark.parametrize("table", sorted(SCHEMA))
def test_every_numeric_column_rejects_values_outside_its_range(cat, table):
    base = cat.table(table).iloc[[0]].astype(object).where(lambda d: d.notna(), "")
    rows, expected = [], []
    for col, spec in SCHEMA[table].items():
        if spec.dtype == "str":
            continue
        for value in _outside(spec):
            rows.append(base.assign(name=f"bad {len(rows)}", **{col: f"{value:.12g}"}))
            expected.append((len(rows), col))
    with pytest.raises(CatalogueError) as err:
        load_catalogue(extra={table: pd.concat(rows, ignore_index=True)})
    found = "\n".join(err.value.problems)
    for row, col in expected:
        assert re.search(rf"row {row} \('bad {row - 1}'\), column '{col}': \S+ is out of range", found), (row, col)
