"""The results page: written from the kept logs, the same bytes from the same logs, clear errors on bad input.

The fixture (``fixtures/results_page/``) is made-up data in the run log's format: two sets, main and
stress, a handful of rows each.
"""

from __future__ import annotations

import json
import shlex
import shutil
from pathlib import Path

import pytest

from leader import attention
from leader.evaluation import results_page, tables

ROOT = Path(__file__).resolve().parents[2]
FIXTURE = Path(__file__).resolve().parent / "fixtures" / "results_page"


def sections(page: str) -> dict[str, str]:
    """The page's level-two sections by heading."""
    out, head = {}, None
    for line in page.splitlines():
        if line.startswith("## "):
            head = line[3:]
            out[head] = ""
        elif head is not None:
            out[head] += line + "\n"
    return out


@pytest.fixture
def results(tmp_path) -> Path:
    """A writable copy of the fixture's results folder."""
    return Path(shutil.copytree(FIXTURE, tmp_path / "results"))


# ---------------------------------------------------------------------- (a) the page from the fixture
def test_the_page_has_the_verdict_the_commands_a_table_per_set_and_the_sets_not_run():
    page = results_page.build_page(FIXTURE)
    lines = page.splitlines()
    assert lines[0] == "# Results on today's code"
    top = "\n".join(lines[:10])
    # the fixture's main set: q = b with behaviours has the lowest at-fault rate of the drivers; the
    # oracle's is lower still, but a ceiling is not a planner that could be named best
    assert "**Best planner** (main set, `results/main/`): DESPOT-Belief + behaviours (q = b)" in top
    assert "3.1 ± 6.2 per 1000 steps over 4 runs; its interval overlaps DESPOT-TTC's (6.2 ± 7.2) and one more" in top
    assert "LEADER has not been evaluated on today's code" in top
    assert "[findings.md](findings.md)" in top

    got = sections(page)
    assert list(got) == ["Fixture: held-out routes (made-up rows)", "Contested set (held-out routes)",
                         "Fixture: stress set (made-up rows)", "Generalisation: the real OpenStreetMap maps",
                         "RL baselines (held-out routes)"]
    main, stress = got["Fixture: held-out routes (made-up rows)"], got["Fixture: stress set (made-up rows)"]
    assert "```sh\nleader eval --planners uniform,ttc,belief_beh,oracle --runs 4 --steps 80 --out results/main\n```" in main
    assert "commit `0000000`, 2026-01-01, on the held-out routes" in main
    assert "```sh\nleader eval --stress --planners uniform,ttc,leader --runs 4 --steps 80 --out results\n```" in stress
    assert "commit `1111111`, 2026-01-02" in stress
    for text in (main, stress):
        overall = [line for line in text.splitlines() if line.startswith("| Planner | Runs |")]
        assert text.count("### All maps") == 1 and len(overall) == 1
    assert "| DESPOT-Belief + behaviours (q = b) | 4 |" in main and "| LEADER | 4 |" in stress
    for title, name in (("Contested set (held-out routes)", "contested"),
                        ("Generalisation: the real OpenStreetMap maps", "summit"),
                        ("RL baselines (held-out routes)", "rl")):
        spec = next(s for s in results_page.SETS if s.name == name)
        assert got[title].strip().startswith(f"Not run on today's code yet; `{spec.command}` makes its log")


def test_the_set_sections_hold_the_tables_module_own_tables():
    page = results_page.build_page(FIXTURE)
    rows = results_page.read_log(FIXTURE / "stress" / "runs.jsonl")
    body = tables.markdown(rows, "Fixture: stress set (made-up rows)").split("\n", 1)[1].strip()
    assert body in page


def test_the_same_logs_give_the_same_bytes(results, tmp_path):
    page = tmp_path / "docs" / "results.md"
    results_page.write_page(results, page)
    first = page.read_bytes()
    results_page.write_page(results, page)
    assert page.read_bytes() == first == results_page.build_page(FIXTURE).encode()
    assert not list(page.parent.glob("*.tmp"))


def test_without_a_main_set_the_verdict_is_read_off_the_first_set_present(results):
    shutil.rmtree(results / "main")
    page = results_page.build_page(results)
    top = "\n".join(page.splitlines()[:10])
    assert "**Best planner** (stress set, `results/stress/`): DESPOT-TTC" in top
    # LEADER has runs there: the paper's headline is checked, with its own sentence
    assert ("**The paper's headline** (stress set, `results/stress/`): Headline claim met (lower collision rate"
            in top)
    assert "distance and smoothness not worse): no." in top
    assert "Not run on today's code yet; `leader eval --planners uniform,ttc,belief_beh,leader,oracle" in page


def test_with_a_contested_set_the_verdict_is_read_off_it(results):
    shutil.copytree(results / "stress", results / "contested")
    about = results / "contested" / "about.toml"
    about.write_text(about.read_text().replace("Fixture: stress set (made-up rows)", "Fixture: contested set"))
    config = json.loads((results / "contested" / "config.json").read_text())
    (results / "contested" / "config.json").write_text(json.dumps({**config, "set": "contested"}))
    log = results / "contested" / "runs.jsonl"
    log.write_text("".join(json.dumps({**json.loads(line), "set": "contested"}) + "\n"
                           for line in log.read_text().splitlines()))
    top = "\n".join(results_page.build_page(results).splitlines()[:10])
    assert "**Best planner** (contested set, `results/contested/`): DESPOT-TTC" in top
    assert "**The paper's headline** (contested set, `results/contested/`)" in top


def test_a_best_planner_apart_from_every_other_is_said_so(results):
    log = results / "main" / "runs.jsonl"
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    for r in rows:  # DESPOT-TTC never at fault, every other planner at fault twice in every run
        r["at_fault_collisions"] = 0 if r["planner"] == "ttc" else 2
        r["at_fault_per_1000_steps"] = 1000.0 * r["at_fault_collisions"] / r["steps"]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    best = results_page.build_page(results).splitlines()[2]
    assert best.startswith("**Best planner** (main set, `results/main/`): DESPOT-TTC, the lowest at-fault")
    assert best.endswith("its interval lies below every other planner's (next: DESPOT-Uniform, 25).")


def test_with_no_set_the_page_says_so(tmp_path):
    page = results_page.build_page(tmp_path / "nothing-here")
    assert "no set has been run on today's code" in page
    assert page.count("Not run on today's code yet") == len(results_page.SETS)


def test_the_commands_of_the_sets_not_run_are_commands_the_eval_parser_takes():
    import argparse

    from leader_cli.commands import eval as eval_cmd

    parser = argparse.ArgumentParser()
    eval_cmd.add_arguments(parser)
    for spec in results_page.SETS:
        words = shlex.split(spec.command)
        assert words[:2] == ["leader", "eval"], spec.command
        args = parser.parse_args(words[2:])
        for p in eval_cmd.planners_of(args):
            attention.planner(p)  # an unknown name fails here
        folder = Path(args.out) / (spec.name if spec.protocol_set != "main" else "")
        assert folder == Path("results") / spec.name, spec.command


def test_the_command_line_writes_the_page_and_reports_bad_input(results, tmp_path, capsys):
    from leader_cli.commands import eval as eval_cmd

    page = tmp_path / "page.md"
    assert eval_cmd.main(["--results-page", "--results-dir", str(results), "--page", str(page)]) == 0
    assert page.read_text() == results_page.build_page(FIXTURE)
    (results / "stress" / "about.toml").unlink()
    assert eval_cmd.main(["--results-page", "--results-dir", str(results), "--page", str(page)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("leader eval: ") and "stress/about.toml: missing" in err
    assert page.read_text() == results_page.build_page(FIXTURE)  # the old page stays
    assert eval_cmd.main(["--no-progress"]) == 2
    assert "--out is required" in capsys.readouterr().err


# ---------------------------------------------------------------------- (b) the committed page
def test_the_committed_page_is_what_the_writer_makes_of_the_committed_logs():
    committed = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    made = results_page.build_page(ROOT / "results")
    assert committed == made, "docs/results.md is not what the kept logs give: run `make results`"


# ---------------------------------------------------------------------- (c) bad input
@pytest.mark.parametrize("field", results_page.FIELDS)
def test_a_missing_about_field_is_named(results, field):
    path = results / "main" / "about.toml"
    kept = [line for line in path.read_text().splitlines() if not line.startswith(f"{field} =")]
    path.write_text("\n".join(kept) + "\n")
    with pytest.raises(results_page.ResultsPageError, match=rf"main/about.toml: missing field {field}$"):
        results_page.build_page(results)


@pytest.mark.parametrize("line, reason", [
    ("colour = \"red\"", "unknown field colour"),
    ("commit = \"not-a-commit\"", "commit must be 7 to 40 lower-case hex digits"),
    ("split = \"validation\"", "split must be one of test, train"),
    ("date = \"18 December\"", "date must be a day, YYYY-MM-DD"),
    ("title = \"\"", "title must be a non-empty string"),
    ("note = \"" + "x" * 700 + "\"", "note has 700 characters"),
    ("title = [", "not a TOML file"),
])
def test_a_bad_about_field_is_named(results, line, reason):
    path = results / "stress" / "about.toml"
    name = line.split(" ")[0]
    kept = [x for x in path.read_text().splitlines() if not x.startswith(f"{name} =")]
    path.write_text("\n".join(kept + [line]) + "\n")
    with pytest.raises(results_page.ResultsPageError, match="stress/about.toml: ") as err:
        results_page.build_page(results)
    assert reason in str(err.value)


def test_the_about_split_must_be_the_logs(results):
    path = results / "main" / "about.toml"
    path.write_text(path.read_text().replace('split = "test"', 'split = "train"'))
    with pytest.raises(results_page.ResultsPageError, match="main/about.toml: split 'train', but config.json says 'test'"):
        results_page.build_page(results)


def append(path: Path, text: str) -> None:
    with open(path, "a") as f:
        f.write(text + "\n")


def a_row(path: Path, **changes) -> dict:
    return {**json.loads(path.read_text().splitlines()[0]), **changes}


def test_an_unreadable_log_line_is_named_with_its_line(results):
    log = results / "main" / "runs.jsonl"
    n = len(log.read_text().splitlines())
    append(log, '{"set": "main", "planner": "ttc", "map"')
    with pytest.raises(results_page.ResultsPageError, match=rf"main/runs.jsonl:{n + 1}: not a JSON line"):
        results_page.build_page(results)


def test_a_log_line_that_lacks_a_field_is_named(results):
    log = results / "main" / "runs.jsonl"
    row = a_row(log, run=99)
    del row["reward"], row["route"]
    append(log, json.dumps(row))
    with pytest.raises(results_page.ResultsPageError, match=r"main/runs.jsonl:17: not a run record, it lacks route, reward"):
        results_page.build_page(results)


def test_a_log_line_with_a_wrong_value_is_named(results):
    log = results / "main" / "runs.jsonl"
    append(log, json.dumps(a_row(log, run=99, distance_m="far")))
    with pytest.raises(results_page.ResultsPageError, match=r"main/runs.jsonl:17: distance_m must be a finite number"):
        results_page.build_page(results)


def test_a_run_logged_twice_is_an_error(results):
    log = results / "main" / "runs.jsonl"
    append(log, json.dumps(a_row(log)))
    with pytest.raises(results_page.ResultsPageError, match=r"main/runs.jsonl:17: run .* is logged twice \(first on line 1\)"):
        results_page.build_page(results)


def test_a_log_whose_rows_mix_sets_is_an_error(results):
    log = results / "stress" / "runs.jsonl"
    append(log, json.dumps(a_row(log, set="main", run=99)))
    with pytest.raises(results_page.ResultsPageError,
                       match=r"stress/runs.jsonl: rows of more than one set \(main \(1 rows\), stress \(12 rows\)\)"):
        results_page.build_page(results)


def test_a_log_of_another_set_than_its_folder_is_an_error(results):
    shutil.move(results / "stress", results / "contested")
    with pytest.raises(results_page.ResultsPageError,
                       match=r"contested/runs.jsonl: its rows are of the 'stress' set, but contested/ holds the 'contested' set"):
        results_page.build_page(results)


@pytest.mark.parametrize("name, reason", [("runs.jsonl", "missing; a set folder holds its run log"),
                                          ("config.json", "missing; leader eval writes it beside runs.jsonl"),
                                          ("about.toml", "missing; every set folder needs one")])
def test_a_set_folder_that_lacks_a_file_is_an_error(results, name, reason):
    (results / "main" / name).unlink()
    with pytest.raises(results_page.ResultsPageError, match=f"main/{name}: {reason}"):
        results_page.build_page(results)


def test_an_empty_log_is_an_error(results):
    (results / "main" / "runs.jsonl").write_text("\n")
    with pytest.raises(results_page.ResultsPageError, match="main/runs.jsonl: holds no runs"):
        results_page.build_page(results)


# ---------------------------------------------------------------------- the contested set's search
def write_candidate(root: Path, name: str, rates: dict[str, list[float]], crowd: dict, scenarios=None,
                    split: str = "train") -> Path:
    """A made-up candidate folder of the contested search: ``rates`` maps planner -> at-fault rate per run."""
    folder = root / results_page.SEARCH / name
    folder.mkdir(parents=True)
    base = json.loads((FIXTURE / "main" / "runs.jsonl").read_text().splitlines()[0])
    lines = []
    for planner, per_run in rates.items():
        for k, rate in enumerate(per_run):
            lines.append(json.dumps({**base, "set": "contested", "planner": planner, "route": f"train-{k}", "run": k,
                                     "at_fault_per_1000_steps": rate, "at_fault_collisions": int(rate > 0)}))
    (folder / "runs.jsonl").write_text("\n".join(lines) + "\n")
    config = {"set": "contested", "split": split, "crowd": crowd, **({"scenarios": scenarios} if scenarios else {})}
    (folder / "config.json").write_text(json.dumps(config))
    (folder / "about.toml").write_text(f'title = "{name}"\ncommand = "leader eval --contested --split train"\n'
                                       f'commit = "abcdef0"\ndate = 2026-01-03\nsplit = "{split}"\n'
                                       'note = "Made-up rows."\n')
    return folder


def test_the_contested_search_gets_one_row_per_candidate_and_the_sampling_share(tmp_path):
    root = Path(shutil.copytree(FIXTURE, tmp_path / "results"))
    write_candidate(root, "a-kept", {"uniform": [10.0] * 4, "oracle_yield": [4.0, 2.0, 4.0, 4.0]}, {"p_cross": 0.3})
    write_candidate(root, "b-spread", {"uniform": [10.0] * 4, "oracle_yield": [0.0, 20.0, 0.0, 0.0]},
                    {"p_cross": 0.5})
    write_candidate(root, "k5", {"belief_beh": [6.0, 6.0, 4.0, 4.0]}, {"p_cross": 0.3})
    write_candidate(root, "k50", {"belief_beh": [4.0, 4.0, 4.0, 2.0]}, {"p_cross": 0.3}, scenarios=50)
    page = results_page.build_page(root)
    got = sections(page)
    heads = list(got)
    assert heads.index(results_page.SEARCH_SPEC.title) == heads.index("Contested set (held-out routes)") + 1
    search = got[results_page.SEARCH_SPEC.title]
    assert "| a-kept | p_cross=0.3 | 4 | 10 | 3.5 ± 1.0 (Oracle+) | -6.5 ± 1.0 | 65% | yes |" in search
    assert "| b-spread | p_cross=0.5 | 4 | 10 |" in search and "| 50% | no |" in search
    # K from config.json, the planner's own where it says none; the pairs are the runs both drove.
    # Each K beside DESPOT-Uniform of the candidate with the same crowd and seeds, run by run.
    assert "| 5 | k5 | 4 | 5.0 ± 1.2 | -5.0 ± 1.2 (4 pairs) |" in search
    assert "| 50 | k50 | 4 | 3.5 ± 1.0 | -6.5 ± 1.0 (4 pairs) |" in search
    assert "K = 50 minus K = 5, run by run over 4 pairs: at-fault -1.5 ± 1.0" in search
    # Without the folder, no section.
    assert results_page.SEARCH_SPEC.title not in results_page.build_page(FIXTURE)


def test_a_search_candidate_on_the_held_out_routes_is_refused(tmp_path):
    root = Path(shutil.copytree(FIXTURE, tmp_path / "results"))
    write_candidate(root, "peeked", {"uniform": [1.0], "oracle_yield": [0.0]}, {}, split="test")
    with pytest.raises(results_page.ResultsPageError, match="peeked.*chosen on the training routes"):
        results_page.build_page(root)


def _alignment_folder(results: Path, with_values: bool = True) -> Path:
    """A made-up alignment check: two attentions, three decisions, two closed-loop runs each."""
    import numpy as np

    folder = results / "alignment"
    folder.mkdir()
    rows = []
    for planner, at_fault in (("uniform_beh", 2), ("belief_beh", 0)):
        for k in range(2):
            rows.append(dict(set="contested", planner=planner, map="magic", route="train-0", run=k, seed=50000 + k,
                             max_steps=80, trials=50, steps=80, reward=-50.0 - 10 * at_fault, collisions=at_fault,
                             collisions_per_1000_steps=12.5 * at_fault, at_fault_collisions=at_fault,
                             at_fault_per_1000_steps=12.5 * at_fault, distance_m=80.0, smoothness=3.0,
                             mean_speed=3.0, latency_mean_s=0.05, latency_p99_s=0.1, wall_s=5.0, pid=1))
    (folder / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (folder / "config.json").write_text(json.dumps(dict(set="contested", steps=80, trials=50, split="train")))
    (folder / "about.toml").write_text('title = "Fixture: alignment"\ncommand = "leader eval --diagnose alignment"\n'
                                       'commit = "2222222"\ndate = 2026-01-03\nsplit = "train"\nnote = "Made up."\n')
    if with_values:
        vhat = np.array([[[-20.0, -18.0], [-10.0, -12.0]]] * 3)  # uniform lower everywhere
        np.savez_compressed(folder / "alignment.npz", vhat=vhat, attentions=np.array(["uniform_beh", "belief_beh"]))
    return folder


def test_the_alignment_check_follows_the_contested_set(results):
    _alignment_folder(results)
    got = sections(results_page.build_page(results))
    names = list(got)
    assert names.index("Fixture: alignment") == names.index("Contested set (held-out routes)") + 1
    text = got["Fixture: alignment"]
    assert "V-hat at 3 decisions of DESPOT-Belief + behaviours (q = b)'s episodes" in text
    assert "| DESPOT-Uniform + behaviours | -19 | -8 | 100% | 2 | 25 | 25 | 25 | -70 |" in text
    assert "Verdict: not enough closed-loop runs to tell: G's direction (the lowest mean V-hat) is DESPOT-Uniform + behaviours" in text


def test_an_alignment_folder_without_its_values_is_named(results):
    folder = _alignment_folder(results, with_values=False)
    with pytest.raises(results_page.ResultsPageError, match="alignment.npz: missing"):
        results_page.build_page(results)
    assert folder.is_dir()


def test_the_closed_loop_signal_joins_the_alignment_check_where_it_was_measured(results):
    import numpy as np

    folder = _alignment_folder(results)
    scores = np.zeros((3, 2, 4))
    scores[..., 3] = 12
    scores[:, 0, 0], scores[:, 1, 0] = [-30.0, -20.0, -25.0], [-5.0, -6.0, -4.0]  # q = b's forks do better
    scores[0, 0, 1] = 1
    np.savez_compressed(folder / "rollouts.npz", scores=scores, attentions=np.array(["uniform_beh", "belief_beh"]))
    text = sections(results_page.build_page(results))["Fixture: alignment"]
    assert "The closed-loop signal at 3 decisions of DESPOT-Belief + behaviours (q = b)'s episodes" in text
    assert "one fork per attention drives 12 decisions" in text and "differ at 100% of the decisions" in text
    assert "| DESPOT-Uniform + behaviours | -25.0 ± 5.8 | -20.0 ± 6.4 | 1 | 28 ± 56 | 25 |" in text
    assert "G's direction (the highest mean return) is DESPOT-Belief + behaviours (q = b)" in text
    np.savez_compressed(folder / "rollouts.npz", scores=scores[..., :2], attentions=np.array(["a", "b"]))
    with pytest.raises(results_page.ResultsPageError, match="rollouts.npz: scores of shape"):
        results_page.build_page(results)
