"""Make the pgmpy reference values in ``tests/data/pgmpy_<net>.json``.

pgmpy is used here only as an independent generator of test data: it reads each
bundled BIF file with its own parser (``pgmpy.readwrite.BIFReader``) and computes, by
its exact variable elimination, for a few fixed evidence sets, every hidden node's
posterior marginal and the log-probability of the evidence.  The tests compare our
engine and our enumeration oracle with these stored numbers, so pgmpy is not needed to
run them.

Run from the repository root (needs ``pip install pgmpy``; no torch)::

    python benchmarks/make_pgmpy_reference.py            # every network below
    python benchmarks/make_pgmpy_reference.py asia alarm

JSON layout (one file per network)::

    {
      "network": "alarm",
      "bif": "tests/data/bif/alarm.bif",
      "generator": "benchmarks/make_pgmpy_reference.py",
      "pgmpy_version": "1.1.2",
      "algorithm": "pgmpy.inference.VariableElimination",
      "rows_renormalised": true (every CPD row divided by its sum, as TabularCPD does),
      "states": {node: [state names, in BIF order]},
      "cases": [
        {
          "evidence": {node: state name},
          "log_probability": log P(evidence) (natural log; 0.0 for no evidence),
          "marginals": {hidden node: [P(node = state | evidence) per state]}
        }, ...
      ]
    }

Marginals are listed for the hidden (unobserved) nodes only, in the state order of
``states``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIF_DIR = ROOT / "tests" / "data" / "bif"
OUT_DIR = ROOT / "tests" / "data"

#: Fixed evidence sets per network: none, one leaf, and several mixed observations.
EVIDENCE: dict[str, list[dict[str, str]]] = {
    "asia": [
        {},
        {"xray": "yes"},
        {"smoke": "yes", "dysp": "yes"},
        {"asia": "yes", "xray": "no", "dysp": "yes"},
    ],
    "cancer": [
        {},
        {"Xray": "positive"},
        {"Xray": "positive", "Dyspnoea": "True", "Pollution": "high"},
    ],
    "earthquake": [
        {},
        {"JohnCalls": "True"},
        {"JohnCalls": "True", "MaryCalls": "True", "Earthquake": "False"},
    ],
    "survey": [
        {},
        {"T": "train"},
        {"A": "young", "T": "car", "R": "big"},
    ],
    "sachs": [
        {},
        {"Akt": "HIGH"},
        {"Erk": "HIGH", "P38": "LOW", "PKA": "AVG"},
        {"Jnk": "HIGH", "Akt": "LOW", "Plcg": "HIGH", "PIP2": "LOW"},
    ],
    "child": [
        {},
        {"LowerBodyO2": "<5", "CO2Report": ">=7.5"},
        {"XrayReport": "Plethoric", "GruntingReport": "yes", "Age": "0-3_days"},
        {
            "LVHreport": "yes",
            "RUQO2": "12+",
            "LowerBodyO2": "5-12",
            "CO2Report": "<7.5",
            "XrayReport": "Oligaemic",
        },
    ],
    "insurance": [
        {},
        {"PropCost": "Million", "Age": "Adolescent"},
        {"MedCost": "TenThou", "DrivHist": "Many", "GoodStudent": "False"},
        {
            "ILiCost": "HundredThou",
            "OtherCar": "True",
            "MakeModel": "SportsCar",
            "Mileage": "FiftyThou",
            "SocioEcon": "Prole",
        },
    ],
    "alarm": [
        {},
        {"HRBP": "HIGH", "CO": "LOW"},
        {"HISTORY": "TRUE", "CVP": "HIGH", "PCWP": "HIGH", "BP": "LOW"},
        {
            "SAO2": "LOW",
            "EXPCO2": "LOW",
            "MINVOL": "ZERO",
            "PRESS": "HIGH",
            "VENTALV": "ZERO",
            "HREKG": "HIGH",
        },
    ],
}


def reference(net: str) -> dict:
    """Compute the reference values of one network with pgmpy."""
    import pgmpy
    from pgmpy.inference import VariableElimination
    from pgmpy.readwrite import BIFReader

    bif = BIF_DIR / f"{net}.bif"
    model = BIFReader(str(bif)).get_model()
    # Some repository files have rows summing to 1 +- 1e-7 (alarm, sachs).  Our
    # TabularCPD renormalises rows; pgmpy does not.  Renormalise here as well, so that
    # the reference is the same distribution to round-off and the tests can be tight.
    for cpd in model.get_cpds():
        cpd.values = cpd.values / cpd.values.sum(axis=0, keepdims=True)
    states = {cpd.variable: list(cpd.state_names[cpd.variable]) for cpd in model.get_cpds()}
    # keep the file's declaration order of the nodes, for readable JSON
    order = [
        line.split()[1] for line in bif.read_text().splitlines() if line.startswith("variable")
    ]
    states = {n: states[n] for n in order}
    infer = VariableElimination(model)
    cases = []
    for evidence in EVIDENCE[net]:
        hidden = [n for n in order if n not in evidence]
        marginals = {}
        for node in hidden:
            # one query per node: a multi-variable query contracts to a joint first
            factor = infer.query([node], evidence=evidence or None, show_progress=False)
            values = [float(factor.get_value(**{node: s})) for s in states[node]]
            marginals[node] = values
        # log P(e) by the chain rule, P(e1) P(e2 | e1) ..., one small query per factor
        # (a joint query over all evidence nodes can be huge in pgmpy's contraction).
        log_p, given = 0.0, {}
        for node, state in evidence.items():
            factor = infer.query([node], evidence=given or None, show_progress=False)
            log_p += math.log(float(factor.get_value(**{node: state})))
            given[node] = state
        cases.append({"evidence": evidence, "log_probability": log_p, "marginals": marginals})
    return {
        "network": net,
        "bif": f"tests/data/bif/{net}.bif",
        "generator": "benchmarks/make_pgmpy_reference.py",
        "pgmpy_version": pgmpy.__version__,
        "algorithm": "pgmpy.inference.VariableElimination",
        "rows_renormalised": True,
        "states": states,
        "cases": cases,
    }


def _dumps(data: dict) -> str:
    """JSON with one line per list of numbers or names (readable diffs, exact floats)."""
    text = json.dumps(data, indent=1)
    flat = re.compile(r"\[\s+([^\[\]{}]*?)\s+\]")
    return flat.sub(lambda m: "[" + " ".join(m.group(1).split()) + "]", text) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("networks", nargs="*", default=list(EVIDENCE), help="network names")
    args = parser.parse_args(argv)
    try:
        import pgmpy  # noqa: F401
    except ImportError:
        print("pgmpy is not installed: pip install pgmpy", file=sys.stderr)
        return 2
    warnings.filterwarnings("ignore")  # pgmpy's deprecation chatter
    for net in args.networks:
        if net not in EVIDENCE:
            print(f"unknown network '{net}' (known: {', '.join(EVIDENCE)})", file=sys.stderr)
            return 2
        t0 = time.perf_counter()
        data = reference(net)
        out = OUT_DIR / f"pgmpy_{net}.json"
        tmp = out.with_suffix(".json.tmp")
        tmp.write_text(_dumps(data))
        tmp.replace(out)  # never leave a half-written reference behind
        print(
            f"{out.relative_to(ROOT)}: {len(data['cases'])} cases, {time.perf_counter() - t0:.1f} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
