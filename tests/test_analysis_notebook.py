"""The example notebook (percent-format script) runs end to end on a small system."""
import pathlib
import runpy

import matplotlib

matplotlib.use("Agg")

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "docs" / "network_analysis.py"


def test_network_analysis_notebook_runs(tmp_path):
    g = runpy.run_path(str(SCRIPT), init_globals={"N": 8, "PHI": 0.9, "OUT_DIR": str(tmp_path)}, run_name="__main__")
    assert (tmp_path / "network_analysis.png").stat().st_size > 1000
    assert g["coord"].Z > 0 and g["rc"].n_clusters >= 1
