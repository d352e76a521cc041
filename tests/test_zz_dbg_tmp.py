from _cli_util import EXAMPLE, cli, cli_env, copy_example
import numpy as np, xarray as xr, mechcal, yaml, os
def test_dbg(cli, tmp_path):
    d = copy_example(tmp_path / "w")
    p = cli("run", "pipeline.yaml", "-o", "out", "-q", cwd=d)
    c = xr.open_dataset(d/"out"/"results.nc").d.values
    r1 = mechcal.run_pipeline(str(d/"pipeline.yaml"), output=tmp_path/"o1")
    print(os.environ.get("MECHCAL_CACHE_DIR"), os.listdir(os.environ["MECHCAL_CACHE_DIR"]))
    print(c - r1.d, r1.n_iterations)
    import numpy; numpy.show_config()
    assert 0
