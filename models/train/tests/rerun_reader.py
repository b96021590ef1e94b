"""Open a mial `.rrd` with Rerun's own reader (rerun-sdk's dataframe API) and check it.

    python models/train/tests/rerun_reader.py RUN.rrd [STEPS]

Fails unless every stream mial writes is there (camera, f, g, ĝ, the arm, the actions and
their probabilities, the stage latencies, the loop's counters) and, given STEPS, the camera
has exactly that many rows on the `step` timeline.
"""
from __future__ import annotations

import sys

import rerun as rr

WANTED = ["/camera", "/camera/f", "/g", "/g_hat", "/arm/tip", "/actions/dx", "/actions/dy", "/actions/dz",
          "/actions/gripper", "/actions/p/dx/1", "/actions/p/gripper/closed", "/latency_ms/vision",
          "/latency_ms/policy", "/loop/misses", "/loop/holds"]


def main() -> int:
    rec = rr.dataframe.load_recording(sys.argv[1])
    entities = {str(c.entity_path) for c in rec.schema().component_columns()}
    missing = [e for e in WANTED if e not in entities]
    if missing:
        print(f"missing entities: {missing}; found {sorted(entities)}")
        return 1
    table = rec.view(index="step", contents="/camera").select().read_all()
    image_cols = [c for c in table.column_names if c.startswith("/camera:") and "buffer" in c.lower()]
    rows = sum(1 for v in table.column(image_cols[0]).to_pylist() if v is not None) if image_cols else 0
    print(f"{sys.argv[1]}: {len(entities)} entities, {rows} camera frames on the step timeline")
    if len(sys.argv) > 2 and rows != int(sys.argv[2]):
        print(f"expected {sys.argv[2]} camera frames")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
