"""The results block of docs/results.md is the one rendered from the committed docs/results.json (published from
a full `make demo` by `make publish-results`), so the page cannot drift from them; `make demo` itself writes
under runs/ only. Pure: no bag, no ROS graph."""

import json

import pytest

from heli_analysis import readme_results as rr


@pytest.fixture(scope="module")
def numbers(repo_root):
    return json.loads((repo_root / "docs" / rr.RESULTS_FILE).read_text(encoding="utf-8"))


def test_results_block_is_rendered_from_docs_results(repo_root, numbers):
    readme = (repo_root / rr.RESULTS_PAGE).read_text(encoding="utf-8")
    assert readme.count(rr.BEGIN_MARKER) == 1 and readme.count(rr.END_MARKER) == 1
    assert rr.readme_block(readme) == rr.render_results_block(numbers)


def test_replacing_the_block_keeps_the_rest(numbers):
    readme = f"# title\n\ntext\n{rr.BEGIN_MARKER}\nstale\n{rr.END_MARKER}\n\n## next\n"
    block = rr.render_results_block(numbers)
    again = rr.replace_results_block(readme, block)
    assert again.startswith(f"# title\n\ntext\n{rr.BEGIN_MARKER}\n") and again.endswith(f"{rr.END_MARKER}\n\n## next\n")
    assert rr.readme_block(again) == block
    assert rr.replace_results_block(again, block) == again


def test_block_follows_the_numbers(numbers):
    """A number changed in results.json changes the rendered block (nothing is typed by hand)."""
    block = rr.render_results_block(numbers)
    changed = json.loads(json.dumps(numbers))
    cnn = changed["tracking"]["whole"]["1"]["feedforward_estimates/cnn"]["theta"]
    cnn["IAE"] = 9.8765
    assert "| 1 | 9.877 / " in rr.render_results_block(changed) and "| 1 | 9.877 / " not in block


def _demo_dir(tmp_path, numbers, full=True):
    demo = tmp_path / "demo-1"
    (demo / "report").mkdir(parents=True)
    (demo / "report" / rr.RESULTS_FILE).write_text(json.dumps(numbers), encoding="utf-8")
    (demo / rr.DEMO_FILE).write_text(json.dumps({"full": full, "cases": [1, 2, 3]}), encoding="utf-8")
    return demo


def test_make_publish_results_publishes_a_full_demo(repo_root, tmp_path, numbers, capsys):
    """`make publish-results` (not `make demo`) rewrites the page's block and the JSON, from the demo's numbers."""
    changed = json.loads(json.dumps(numbers))
    changed["tracking"]["whole"]["1"]["feedforward_estimates/cnn"]["theta"]["IAE"] = 9.8765
    demo = _demo_dir(tmp_path, changed)
    readme, results = tmp_path / "results.md", tmp_path / "docs" / rr.RESULTS_FILE
    original = (repo_root / rr.RESULTS_PAGE).read_text(encoding="utf-8")
    readme.write_text(original, encoding="utf-8")
    assert rr.main([str(demo), "--page", str(readme), "--json", str(results)]) == 0
    assert json.loads(results.read_text(encoding="utf-8")) == changed
    new = readme.read_text(encoding="utf-8")
    assert rr.readme_block(new) == rr.render_results_block(changed) and "| 1 | 9.877 / " in new
    assert new.split(rr.BEGIN_MARKER)[0] == original.split(rr.BEGIN_MARKER)[0]  # the rest kept
    assert new.split(rr.END_MARKER)[1] == original.split(rr.END_MARKER)[1]


def test_make_publish_results_refuses_a_partial_or_missing_demo(tmp_path, numbers, capsys):
    readme = tmp_path / "results.md"
    readme.write_text(f"{rr.BEGIN_MARKER}\nold\n{rr.END_MARKER}\n", encoding="utf-8")
    args = ["--page", str(readme), "--json", str(tmp_path / "r.json")]
    assert rr.main([str(_demo_dir(tmp_path, numbers, full=False))] + args) == 3
    assert rr.main([str(tmp_path / "nothing")] + args) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "partial demo" in err[0] and "not a finished demo run" in err[1]
    assert readme.read_text(encoding="utf-8").count("old") == 1 and not (tmp_path / "r.json").exists()


def test_make_demo_writes_no_tracked_file(repo_root):
    """The demo names neither the README nor docs/ (nor the results page): its outputs go under its --out
    directory (runs/)."""
    import ast

    tree = ast.parse((repo_root / "bringup" / "demo.py").read_text(encoding="utf-8"))
    strings = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)]
    assert not [s for s in strings if s in ("README.md", "docs", "results.md") or s.startswith("docs/")]
