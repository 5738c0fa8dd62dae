"""One digest of the source keys both the result stores and numba's cache, over one file set."""

from __future__ import annotations

from graspsim import jitcache, sourcedigest
from graspsim.experiments.plan import code_version


def test_the_file_set_covers_what_computes_a_run():
    names = {n for n, _ in sourcedigest.source_files()}
    # the core, the plants, the tissue laws, every controller subpackage, the run record, the model
    for need in ("graspsim/runner.py", "graspsim/plants/ode.py", "graspsim/tissues/qlv.py",
                 "graspsim/controllers/core/base.py", "graspsim/controllers/feedback/fldb.py",
                 "graspsim/controllers/estimation/state_ekf.py", "graspsim/controllers/optimal/transcription.py",
                 "graspsim/controllers/mpc/nominal.py", "graspsim/experiments/runs.py",
                 "graspsim/experiments/plan.py", "graspsim/experiments/store.py", "graspsim/mjcf/grasper.xml"):
        assert need in names, need
    # and leaves out what only presents or measures
    for never in ("graspsim/cli.py", "graspsim/commands/map.py", "graspsim/bench/runs.py",
                  "graspsim/viz/figures.py", "graspsim/experiments/noisemap.py", "graspsim/sourcedigest.py",
                  "graspsim/report/docs.py"):
        assert never not in names, never
    assert all("__pycache__" not in n for n in names)


def test_both_keys_are_the_one_digest():
    assert code_version().endswith(f"src {sourcedigest.digest()[:12]}")
    import numba

    assert jitcache.source_digest() == sourcedigest.digest(f"numba {numba.__version__}")[:16]
    assert jitcache.source_digest() != sourcedigest.digest()[:16]  # the numba version is in the cache's key


def test_a_file_is_hashed_by_its_relative_path(tmp_path):
    """Moving a file to another subpackage, or swapping two files of the same name, is another digest."""

    def tree(files):
        root = tmp_path / str(len(list(tmp_path.iterdir())))
        for rel, text in files.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_text(text)
        return sourcedigest.digest_of(sorted(sourcedigest.tree_files("pkg", root)))

    base = tree({"mpc/law.py": "a = 1\n", "feedback/law.py": "a = 2\n"})
    assert tree({"mpc/law.py": "a = 1\n", "feedback/law.py": "a = 2\n"}) == base  # same tree, same digest
    assert tree({"mpc/law.py": "a = 2\n", "feedback/law.py": "a = 1\n"}) != base  # swapped contents
    assert tree({"optimal/law.py": "a = 1\n", "feedback/law.py": "a = 2\n"}) != base  # a moved file
    assert tree({"mpc/law.py": "a = 1\n", "feedback/law.py": "a = 3\n"}) != base  # an edit
    assert tree({"mpc/law.py": "a = 1\n", "feedback/law.py": "a = 2\n", "mpc/__pycache__/x.py": "b"}) == base


def test_the_cache_locator_takes_the_controller_subpackages():
    import graspsim.controllers.mpc.tree_sqp as tree_sqp
    import graspsim.runner as runner

    assert sourcedigest.in_digest(tree_sqp.__file__) and sourcedigest.in_digest(runner.__file__)
    assert not sourcedigest.in_digest(__file__)
