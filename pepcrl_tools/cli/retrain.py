"""``pepcrl-tools retrain RUN... --out DIR [--replay]``: learners rebuilt from logs alone.

Without ``--replay``: G is rebuilt from the logged episodes of every RUN (any algorithm;
heuristic runs too), streamed through the reader with G bounded by its capacity. The
offline PN trainer fits the PN on the (experience, agent parameters, Δr) triples of the
training runs among the inputs (their update schedule replayed) and reports held-out MSE
beside the mean-Δr predictor's; then N DQN agents train on the logged transitions with
PN-prioritized (``--sampling pn``, annealing + IS as online) or uniform sampling. That
training is recorded in DIR like an online run (``/learner/update``,
``/learner/checkpoint``; ``checkpoints/epoch_K/``), so ``record --checkpoint DIR`` runs it.

With ``--replay``: RUN's online update schedule is re-executed from its logs and every
logged checkpoint hash checked; the first divergence is named (epoch, agent, tensor).
Exit code 0 when everything was reproduced, 1 on a divergence or missing episodes, 2 on
bad input.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated, Any, Literal

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from pepcrl_tools.cli.common import UserError, cli_errors, console, err_console

Sampling = Literal["pn", "uniform"]


def _progress() -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("episodes {task.fields[episodes]}  updates {task.fields[updates]}"),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        console=err_console,
        transient=False,
    )


def _warn_skipped(lines: list[str]) -> None:
    for line in lines:
        err_console.print(f"[yellow]warning:[/] skipped: {line}", highlight=False, soft_wrap=True)


def _run_replay(run: Path, out: Path | None) -> int:
    import torch

    from pepcrl_tools.offline.logs import OfflineInputError
    from pepcrl_tools.offline.replay import replay_run

    torch.set_num_threads(1)
    if out is not None and out.exists() and any(out.iterdir()):
        raise UserError(f"{out}: exists and is not empty; pick a new folder")
    with _progress() as bar:
        task = bar.add_task(f"replay {run.name}", total=None, episodes=0, updates=0, status="")
        counts = {"episodes": 0, "updates": 0}

        def on_episode(_ref: Any) -> None:
            counts["episodes"] += 1
            bar.update(task, episodes=counts["episodes"])

        def on_epoch(ep: Any) -> None:
            counts["updates"] += int(ep.update is not None)
            bar.update(task, updates=counts["updates"], advance=1)

        try:
            report = replay_run(run, out_dir=out, on_episode=on_episode, on_epoch=on_epoch)
        except OfflineInputError as exc:
            raise UserError(str(exc)) from None
    _warn_skipped(report.skipped)
    epochs = report.epochs_replayed
    span = f"epochs {epochs[0]}..{epochs[-1]}" if epochs else "no epoch"
    if out is not None:
        (out / "replay.json").write_text(json.dumps(_report_dict(report), indent=2))
    if report.divergence is not None:
        console.print(f"[bold red]diverged[/] at {report.divergence.describe()}", highlight=False)
        ck = report.checkpoint_divergence
        if ck is not None and ck is not report.divergence:
            console.print(f"first differing checkpoint: {ck.describe()}", highlight=False)
        console.print(
            f"before it: {report.checkpoint_files_checked} checkpoint files and "
            f"{report.updates_checked} update records matched ({span} replayed)",
            highlight=False,
        )
        return 1
    if report.stopped is not None:
        console.print(
            f"[yellow]incomplete:[/] {report.stopped}; {span} replayed, "
            f"{report.checkpoint_files_checked} checkpoint files reproduced", highlight=False,
        )  # fmt: skip
        return 1
    console.print(
        f"[bold green]reproduced[/] {report.checkpoint_files_checked} checkpoint files bit for bit "
        f"({span}; {report.updates_checked} update records, {report.pn_checked} PN updates equal)",
        highlight=False,
    )
    return 0


def _report_dict(report: Any) -> dict[str, Any]:
    def div(d: Any) -> Any:
        return None if d is None else {**vars(d), "text": d.describe()}

    return {
        "run": str(report.run),
        "reproduced": report.reproduced,
        "epochs_replayed": report.epochs_replayed,
        "updates_checked": report.updates_checked,
        "pn_checked": report.pn_checked,
        "checkpoint_files_checked": report.checkpoint_files_checked,
        "divergence": div(report.divergence),
        "checkpoint_divergence": div(report.checkpoint_divergence),
        "stopped": report.stopped,
        "skipped": report.skipped,
    }


def _open_sources(runs: list[Path], kinds: list[str] | None) -> list[Any]:
    from pepcrl_tools.offline.logs import open_logged

    sources = [open_logged(r, kinds=kinds) for r in runs]
    for src in sources:
        _warn_skipped(src.skipped)
    if not any(src.refs for src in sources):
        why = next((s for src in sources for s in src.skipped), "no complete episode")
        names = ", ".join(str(r) for r in runs)
        raise UserError(f"{names}: no usable episode ({why})")
    shapes = {(r.map_sha256, r.n_pursuers, r.n_evaders) for src in sources for r in src.refs}
    if len({sha for sha, _, _ in shapes}) > 1:
        raise UserError("the runs were recorded on different maps; retrain takes one map")
    if len({(n, m) for _, n, m in shapes}) > 1:
        raise UserError("the runs have different scenarios (P and E); retrain takes one")
    return sources


def _fit_pn(
    sources: list[Any], spec: Any, map_enc: Any, epochs: int, seed: int, bar: Progress, task: Any,
    counts: dict[str, int],
) -> tuple[Any, Any]:  # fmt: skip
    """Replay the training runs among ``sources`` for their PN triples; fit a fresh PN."""
    from pepcrl_tools.agents import registry
    from pepcrl_tools.agents.pepcrl import build_networks
    from pepcrl_tools.offline.pn_fit import PNFitConfig, fit_pn
    from pepcrl_tools.offline.replay import replay_run

    triples: list[Any] = []
    for src in sources:
        tc = src.manifest.get("train_config") or {}
        if not registry.uses_pn(str(tc.get("algo"))):
            continue

        def on_episode(_ref: Any, name: str = src.path.name) -> None:
            counts["replayed"] += 1
            bar.update(task, status=f"replaying {name} for PN triples",
                       episodes=counts["episodes"] + counts["replayed"])  # fmt: skip

        report = replay_run(src.path, collect_pn=True, on_episode=on_episode)
        if report.divergence is not None:
            _warn_skipped([f"{src.path}: replay diverged ({report.divergence.describe()}); "
                           "PN triples up to there are used"])  # fmt: skip
        triples.extend(report.pn_triples)
    if not triples:
        return None, None
    pn = build_networks(spec, map_enc)[3]
    p = pn.n_params
    usable = [
        t for t in triples if t.theta_NP.shape[1] == p and t.feats_RF.shape[1] == pn.transition_dim
    ]
    if len(usable) < len(triples):
        _warn_skipped([f"{len(triples) - len(usable)} PN triples of another network shape"])
    if not usable:
        return None, None
    bar.update(task, status=f"fitting the PN on {len(usable)} logged updates")
    fit = fit_pn(pn, usable, PNFitConfig(epochs=epochs, lr=spec.pn.lr, seed=seed))
    return pn.state_dict(), fit


def _plain(obj: Any) -> Any:
    """numpy scalars and arrays as JSON values."""
    if hasattr(obj, "tolist"):
        return _finite(obj.tolist())
    return _finite(float(obj))


def _finite(obj: Any) -> Any:
    """``obj`` with every NaN or infinite float replaced by None."""
    import math

    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if hasattr(obj, "item") and hasattr(obj, "dtype") and getattr(obj, "ndim", 1) == 0:
        return _finite(obj.item())
    return obj


def _run_offline(
    runs: list[Path], *, out: Path, sampling: Sampling, capacity: int, episodes_per_update: int,
    passes: int, gradient_steps: int | None, checkpoint_every: int, kinds: list[str] | None,
    pn_epochs: int, seed: int,
) -> None:  # fmt: skip
    import numpy as np
    import torch

    from pepcrl_tools.offline.dqn import OfflineConfig, offline_spec, train_offline
    from pepcrl_tools.offline.logs import learner_spec, map_encoding
    from recorders import RunWriter

    torch.set_num_threads(1)
    if min(capacity, episodes_per_update, passes) < 1:
        raise UserError("--capacity, --episodes-per-update and --passes must be >= 1")
    if out.exists() and any(out.iterdir()):
        raise UserError(f"{out}: exists and is not empty; pick a new folder")
    sources = _open_sources(runs, kinds)
    first = next(src for src in sources if src.refs)
    map_enc, net = map_encoding(first.run)
    base_src = next((s for s in sources if "train_config" in s.manifest and s.refs), first)
    manifest = dict(base_src.manifest)
    manifest.setdefault("n_pursuers", first.refs[0].n_pursuers)
    manifest.setdefault("n_evaders", first.refs[0].n_evaders)
    try:
        base = learner_spec(manifest)
    except (TypeError, ValueError, AttributeError) as exc:
        raise UserError(
            f"{base_src.path}: manifest.json holds a config that does not load: {exc}"
        ) from None
    n_episodes = sum(len(s.refs) for s in sources)
    cfg = OfflineConfig(
        sampling=sampling, capacity=capacity, episodes_per_update=episodes_per_update,
        passes=passes, gradient_steps=gradient_steps, checkpoint_every=checkpoint_every, seed=seed,
    )  # fmt: skip
    spec, planned = offline_spec(base, cfg, n_episodes=n_episodes)
    ref0 = first.refs[0]
    counts = {"episodes": 0, "updates": 0, "replayed": 0}
    summary: dict[str, Any] = {}
    with _progress() as bar:
        task = bar.add_task("retrain", total=n_episodes * passes, episodes=0, updates=0, status="")
        pn_state = fit = None
        if pn_epochs > 0:
            pn_state, fit = _fit_pn(sources, spec, map_enc, pn_epochs, seed, bar, task, counts)
        if sampling == "pn" and pn_state is None:
            _warn_skipped(["no training run with PN updates among the inputs: the PN that "
                           "prioritizes sampling is untrained"])  # fmt: skip
        writer = RunWriter(
            out,
            manifest={
                "kind": "retrain", "algo": spec.train.algo, "map_name": ref0.map_name,
                "map_sha256": ref0.map_sha256, "scenario": ref0.scenario,
                "n_pursuers": spec.n_pursuers, "n_evaders": spec.n_evaders, "seed": seed,
                "sources": [str(r) for r in runs], "kinds": kinds,
                "offline_config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
                "train_config": spec.train.to_dict(), "dqn_config": spec.dqn.to_dict(),
                "pn_config": spec.pn.to_dict(), "cognition_config": spec.cognition.to_dict(),
                "sim_config": ref0.sim_config,
            },
            net_xml=first.run.network_xml(),
        )  # fmt: skip

        def on_episode(_ref: Any) -> None:
            counts["episodes"] += 1
            bar.update(task, advance=1, status="training", episodes=counts["episodes"])

        def on_update(rec: Any) -> None:
            counts["updates"] += 1
            bar.update(task, updates=f"{counts['updates']}/{planned}")
            pos = np.searchsorted(rec.entry_ids, rec.chosen_ids)
            for n in range(rec.pn_scores.shape[0]):
                writer.write_update(
                    agent=n, epoch=rec.epoch, pn_scores=rec.pn_scores[n],
                    sampling_probs=rec.probabilities[n], chosen_ids=rec.chosen_ids[n],
                    beta=rec.beta, is_weights=rec.is_weights[n][pos[n]],
                    dqn_loss=float(rec.dqn_loss[n]), epsilon=rec.epsilon,
                )  # fmt: skip

        def on_checkpoint(epoch: int, entries: list[Any]) -> None:
            from pepcrl_tools.offline.replay import agent_id_of

            for agent, sha, path in entries:
                writer.write_checkpoint(
                    epoch=epoch, agent=agent_id_of(agent), sha256=sha, path=path
                )

        with writer:
            result = train_offline(
                spec, map_enc, sources, cfg, pn_state=pn_state, checkpoint_dir=out / "checkpoints",
                on_episode=on_episode, on_update=on_update, on_checkpoint=on_checkpoint,
            )  # fmt: skip
    del net
    if fit is not None:
        console.print(
            f"offline PN: fitted on {fit.n_train} logged PN updates, {fit.n_heldout} held out "
            f"({fit.pairs_heldout} pairs): held-out MSE {fit.heldout_mse:.6g} "
            f"(before fitting {fit.heldout_mse_before:.6g}); mean-Δr predictor "
            f"{fit.baseline_mse:.6g}; train MSE {fit.train_mse:.6g}", highlight=False,
        )  # fmt: skip
        summary["pn_fit"] = vars(fit)
    last = result.checkpoints[-1][0] if result.checkpoints else None
    summary.update({
        "updates": result.updates, "planned_updates": planned,
        "episodes_read": result.episodes_read, "capacity": spec.train.max_cap,
        "buffer_peak_bytes": result.buffer_peak_bytes, "sampling": sampling,
        "checkpoints": [e for e, _ in result.checkpoints],
    })  # fmt: skip
    # strict JSON: a figure that is not finite (no held-out PN updates, say) is null
    text = json.dumps(_finite(summary), indent=2, default=_plain, allow_nan=False)
    tmp = out / "retrain.json.tmp"
    tmp.write_text(text)
    os.replace(tmp, out / "retrain.json")  # written last: it marks a finished retrain
    console.print(
        f"trained {spec.n_pursuers} DQN agents offline ({sampling} sampling): "
        f"{result.updates} updates over {result.episodes_read} logged episodes, G capacity "
        f"{spec.train.max_cap}; checkpoints in {out / 'checkpoints'}"
        + (f" (last epoch_{last:05d})" if last is not None else ""), highlight=False,
    )  # fmt: skip


@cli_errors
def retrain(
    runs: Annotated[
        list[Path],
        typer.Argument(metavar="RUN...", help="Run folders (or .mcap files) to learn from."),
    ],
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder for the retrained learner (new or empty).")
    ] = None,
    replay: Annotated[
        bool, typer.Option("--replay", help="Re-execute RUN's logged update schedule and check it.")
    ] = False,
    sampling: Annotated[
        str, typer.Option(help="pn: PN-prioritized with annealing and IS; uniform.")
    ] = "pn",
    capacity: Annotated[int, typer.Option(min=1, help="Capacity of G, in experiences.")] = 120,
    episodes_per_update: Annotated[
        int, typer.Option(min=1, help="Logged episodes added to G between two Algorithm 1 updates.")
    ] = 2,
    passes: Annotated[int, typer.Option(min=1, help="Passes over the logs.")] = 1,
    gradient_steps: Annotated[
        int | None, typer.Option(min=1, help="Gradient steps per update (default: the run's).")
    ] = None,
    checkpoint_every: Annotated[
        int, typer.Option(min=0, help="Checkpoint every K updates (0: never).")
    ] = 10,
    kind: Annotated[
        list[str] | None,
        typer.Option(help="Episode kinds to learn from (train, test, eval; default all)."),
    ] = None,
    pn_epochs: Annotated[int, typer.Option(min=0, help="Passes of the offline PN trainer.")] = 50,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the offline learner (>= 0).")] = 0,
) -> None:
    """Rebuild G from logs and train the PN and N DQN agents offline, or --replay a run."""
    if not runs:
        raise UserError("give at least one RUN")
    for r in runs:
        if not r.exists():
            raise UserError(f"{r}: no such run")
    if replay:
        if len(runs) != 1:
            raise UserError("--replay takes exactly one RUN")
        code = _run_replay(runs[0], out)
        if code:
            raise typer.Exit(code=code)
        return
    if out is None:
        raise UserError("--out DIR is required (where the retrained learner goes)")
    if sampling not in ("pn", "uniform"):
        raise UserError(f"--sampling must be pn or uniform, not {sampling!r}")
    _run_offline(
        runs, out=out, sampling=sampling, capacity=capacity,  # type: ignore[arg-type]
        episodes_per_update=episodes_per_update, passes=passes, gradient_steps=gradient_steps,
        checkpoint_every=checkpoint_every, kinds=kind, pn_epochs=pn_epochs, seed=seed,
    )  # fmt: skip
