"""The thesis's published results (benchmarks/thesis/published/*.csv, Tables 6.7-6.20):
column names, value ranges, table shapes and spot values checked against the thesis text."""

from pathlib import Path

import pandas as pd
import pytest

PUBLISHED = Path(__file__).resolve().parents[1] / "benchmarks" / "thesis" / "published"

#: the agreed column names; ``it_mse`` is the thesis's "MSE" (standard error of the mean,
#: see published/README.md) of the number of iterations, which Tables 6.10-6.20 give where
#: Table 6.7 gives a standard deviation (``it_sd``).
COLUMNS = ("test", "key", "robot", "setting", "success_pct", "in_range_pct",
           "avg_iter_time_ms", "it_min", "it_max", "it_mean", "it_median", "it_sd", "it_mse",
           "time_mean_ms", "time_median_ms", "time_mse")
ROBOTS = ("puma", "pa10", "pr2_right_arm", "exo")
KEY_PREFIX = {"puma": "PUMA-", "pa10": "PA10-", "pr2_right_arm": "PR2ARM-", "exo": "EXO-"}

#: file -> (thesis test number, table rows)
TABLES = {"test01": (1, 5), "test03": (3, 16), "test05": (5, 44), "test08": (8, 20),
          "test09": (9, 4), "test10": (10, 4)}


def load(name):
    return pd.read_csv(PUBLISHED / f"{name}.csv")


def value(name, key, column):
    df = load(name)
    row = df[df["key"] == key]
    assert len(row) == 1, f"{name}: key {key!r} appears {len(row)} times"
    return float(row[column].iloc[0])


def test_every_table_is_present_and_documented():
    files = sorted(p.stem for p in PUBLISHED.glob("*.csv"))
    assert files == sorted(TABLES)
    readme = (PUBLISHED / "README.md").read_text(encoding="utf-8")
    for table in ("6.7", "6.10", "6.12", "6.16", "6.18", "6.20"):
        assert f"Table {table}" in readme


@pytest.mark.parametrize("name", sorted(TABLES))
def test_columns_and_ranges(name):
    df = load(name)
    test_no, n_rows = TABLES[name]
    assert set(df.columns) <= set(COLUMNS), set(df.columns) - set(COLUMNS)
    for col in ("test", "key", "robot", "setting", "success_pct", "it_min", "it_mean",
                "it_median", "time_mean_ms", "time_median_ms", "time_mse"):
        assert col in df.columns, col
    assert len(df) == n_rows
    assert not df.isna().any().any()
    assert (df["test"] == test_no).all()
    assert df["key"].is_unique
    assert df["robot"].isin(ROBOTS).all()
    for robot, key in zip(df["robot"], df["key"]):
        assert key.startswith(KEY_PREFIX[robot]), (robot, key)
    for col in ("success_pct", "in_range_pct"):
        if col in df.columns:
            assert df[col].between(0.0, 100.0).all(), col
    # order statistics of the iteration counts are consistent with each other
    assert (df["it_min"] <= df["it_median"]).all()
    assert (df["it_min"] <= df["it_mean"]).all()
    if "it_max" in df.columns:
        assert (df["it_median"] <= df["it_max"]).all()
        assert (df["it_mean"] <= df["it_max"]).all()
    positive = [c for c in df.columns if c.startswith(("avg_", "time_", "it_s", "it_m"))]
    assert (df[positive] > 0).all().all()


def test_table_6_7_spot_values():
    assert value("test01", "PUMA-JT", "success_pct") == 33.0
    assert value("test01", "PA10-JPI", "success_pct") == 100.0
    assert value("test01", "PUMA-JI", "it_sd") == 477.407
    assert value("test01", "PA10-JT", "time_median_ms") == 1005.867
    assert value("test01", "PUMA-JT", "it_min") == 302


def test_table_6_10_spot_values():
    assert value("test03", "PUMA-JPI-GPM", "success_pct") == 96.4
    assert value("test03", "PUMA-JPI-GPM", "in_range_pct") == 62.0
    assert value("test03", "EXO-JPI-GPM", "in_range_pct") == 0.6
    assert value("test03", "PR2ARM-JPI-VJM(TM)", "success_pct") == 96.9
    assert value("test03", "EXO-JPI-VJM(LM)", "time_mse") == 0.92
    # with VJM every solution is in range: both columns agree
    df = load("test03")
    vjm = df[df["setting"].str.startswith("VJM")]
    assert (vjm["success_pct"] == vjm["in_range_pct"]).all()


def test_table_6_12_spot_values():
    # the worked example under Table 6.12: mean 33.124 ms, MSE 0.643 -> 95% CI (31.863, 34.384)
    mean = value("test05", "PUMA-JPI-AxInPr(ijk)", "time_mean_ms")
    se = value("test05", "PUMA-JPI-AxInPr(ijk)", "time_mse")
    assert (mean, se) == (33.124, 0.643)
    assert round(mean - 1.96 * se, 3) == 31.864  # the thesis prints 31.863 (truncated)
    assert round(mean + 1.96 * se, 3) == 34.384
    assert value("test05", "PA10-JPI-ReOrVe(EXP)", "success_pct") == 98.6
    assert value("test05", "EXO-JPI-ReRoAn", "success_pct") == 12.4
    assert value("test05", "EXO-JPI-DiNoQu", "it_min") == 1
    assert sorted(load("test05")["setting"].unique()) == sorted(
        ["AxInPr(ijk)", "AxInPr(ik)", "DiNoQu", "DiOrVe(IDTY)", "ReOrVe(IDTY)", "DiOrVe(EXP)",
         "ReOrVe(EXP)", "DiOrVe(BaTr)", "ReOrVe(BaTr)", "ReRoAn", "ReRoMaTr"])


def test_table_6_16_spot_values():
    # "The best performance is achieved with three runs and 20 iterations capacity"
    assert value("test08", "PUMA-DLS(ADF)-MNI:20-MSPT3", "success_pct") == 91.0
    assert value("test08", "EXO-DLS(ADF)-MNI:20-MSPT3", "success_pct") == 91.0
    assert value("test08", "PA10-DLS(ADF)-MNI:60-MSPT1", "success_pct") == 95.2
    assert value("test08", "PR2ARM-DLS(ADF)-MNI:15-MSPT4", "time_median_ms") == 13.905


def test_tables_6_18_and_6_20_spot_values():
    assert value("test09", "EXO-DLS(ADF)-KDT", "success_pct") == 98.2
    assert value("test09", "PA10-DLS(ADF)-KDT", "success_pct") == 100.0
    assert value("test09", "PUMA-DLS(ADF)-KDT", "it_mean") == 12.565
    # "We achieved %100 success for three of the manipulators! Even for PUMA ... (%99.6)"
    t10 = load("test10").set_index("robot")["success_pct"]
    assert t10.to_dict() == {"puma": 99.6, "pa10": 100.0, "pr2_right_arm": 100.0, "exo": 100.0}
    assert value("test10", "PUMA-DLS(ADF)-KDT", "it_max") == 200
    assert value("test10", "PR2ARM-DLS(ADF)-KDT", "it_max") == 131
