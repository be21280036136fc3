"""`retrain RUN --replay`: an online run's update schedule re-executed from its logs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from pepcrl_tools.cli.main import app
from pepcrl_tools.offline.replay import replay_run
from pepcrl_tools.sim.types import EpisodeSummary
from recorders import RunWriter, open_run

runner = CliRunner()

torch.set_num_threads(1)


def _record(out: Path, *extra: str) -> None:
    res = runner.invoke(app, ["record", "--map", "tiny", "--scenario", "P3-E1", "--algo", "pepcrl",
                              "--epochs", "3", "--seed", "1", "--max-steps", "60",
                              "--updates-per-epoch", "5", "--max-cap", "6",
                              "--out", str(out), *extra])  # fmt: skip
    assert res.exit_code == 0, res.output


@pytest.fixture(scope="module")
def pepcrl_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "pepcrl"
    _record(out)
    return out


def copy_run(src: Path, dst: Path, *, change=None, hashes=None) -> None:
    """Rewrite a run through ``recorders`` (episodes, learner records, checkpoints), with
    ``change(ref, data)`` applied to each episode's arrays before it is written and the
    logged checkpoint hashes of ``hashes`` ((epoch, agent) -> sha256) replaced."""
    run = open_run(src)
    manifest = {k: v for k, v in run.manifest.items() if k not in ("schema_version", "format")}
    updates = list(run.updates())
    pns = list(run.pn_updates())
    ckpts = list(run.checkpoints())
    epochs = sorted({e.epoch for e in run.episodes})
    with RunWriter(dst, manifest=manifest, net_xml=run.network_xml(), rotate_on_epoch=True) as w:
        for epoch in epochs:
            for u in (u for u in updates if u.epoch == epoch):
                w.write_update(agent=u.agent, epoch=u.epoch, pn_scores=u.pn_scores,
                               sampling_probs=u.sampling_probs, chosen_ids=u.chosen_ids,
                               beta=u.beta, is_weights=u.is_weights, dqn_loss=u.dqn_loss,
                               epsilon=u.epsilon, update=u.update)  # fmt: skip
            refs = [r for r in run.episodes if r.epoch == epoch]
            for data in run.iter_episode_data(refs):
                ref = data.ref
                if change is not None:
                    change(ref, data)
                ep = w.begin_episode({
                    "run_id": ref.run_id, "episode_id": ref.episode_id, "seed": ref.seed,
                    "map_name": ref.map_name, "map_sha256": ref.map_sha256,
                    "scenario": ref.scenario, "n_pursuers": ref.n_pursuers,
                    "n_evaders": ref.n_evaders, "algo": ref.algo, "kind": ref.kind,
                    "epoch": ref.epoch, "detail": ref.detail, "sim_config": ref.sim_config,
                    "extra": ref.extra,
                })  # fmt: skip
                for i in range(data.n_frames):
                    ep.write_step(data.frame(i), q_values=data.q_values[i],
                                  attention=data.attention[i], feature=data.feature[i])  # fmt: skip
                ep.end(EpisodeSummary(steps=ref.steps, success=ref.success,
                                      captures=list(ref.captures),
                                      reward_per_agent=ref.reward_per_agent,
                                      teleports=ref.teleports,
                                      agent_teleports=ref.agent_teleports))  # fmt: skip
            for p in (p for p in pns if p.epoch == epoch):
                w.write_pn_update(delta_r=p.delta_r, pn_loss=p.pn_loss, epoch=p.epoch,
                                  update=p.update)  # fmt: skip
            for c in (c for c in ckpts if c.epoch == epoch):
                sha = (hashes or {}).get((c.epoch, c.agent), c.sha256)
                w.write_checkpoint(epoch=c.epoch, agent=c.agent, sha256=sha, path=c.path)
    shutil.copytree(src / "checkpoints", dst / "checkpoints")


def test_replay_reproduces_every_checkpoint_hash(pepcrl_run, tmp_path):
    out = tmp_path / "replayed"
    res = runner.invoke(app, ["retrain", str(pepcrl_run), "--replay", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "reproduced 15 checkpoint files bit for bit" in res.output
    logged = {(c.epoch, c.agent): c.sha256 for c in open_run(pepcrl_run).checkpoints()}
    assert len(logged) == 3 * 5  # 3 epochs x (3 pursuers, cognition, PN)
    report = json.loads((out / "replay.json").read_text())
    assert report["reproduced"] and report["checkpoint_files_checked"] == 15
    assert report["updates_checked"] == 2 * 3 and report["pn_checked"] == 2
    # the replayed files are the run's files, byte for byte
    for d in sorted((pepcrl_run / "checkpoints").iterdir()):
        for f in sorted(d.iterdir()):
            assert (out / "checkpoints" / d.name / f.name).read_bytes() == f.read_bytes()


def test_an_untouched_copy_replays(pepcrl_run, tmp_path):
    copy_run(pepcrl_run, tmp_path / "copy")
    report = replay_run(tmp_path / "copy")
    assert report.reproduced and report.checkpoint_files_checked == 15


def _bump(epoch: int, agent: int = 0, t: int = 5):
    done = []

    def change(ref, data):
        if ref.kind == "train" and ref.epoch == epoch and not done:
            data.pursuer_reward[t, agent] += 1.0
            done.append(ref.episode_id)

    return change


def test_changed_reward_in_epoch_1_diverges_at_its_pn_update_and_not_before(pepcrl_run, tmp_path):
    # epoch 1's episodes enter G after epoch 1's DQN update: their first use is the PN
    # update of epoch 1 (through r_1 and Δr); everything before it must still match
    copy_run(pepcrl_run, tmp_path / "copy", change=_bump(epoch=1))
    report = replay_run(tmp_path / "copy")
    div = report.divergence
    assert div is not None and (div.epoch, div.stage, div.agent, div.field) == (
        1, "pn", "PN", "delta_r",
    )  # fmt: skip
    assert report.updates_checked == 3  # epoch 1's DQN update, all three agents, matched
    assert report.checkpoint_files_checked == 5 + 3  # epoch 0, then epoch 1's pursuers
    ck = report.checkpoint_divergence
    assert ck is not None and (ck.epoch, ck.agent) == (1, "PN") and ck.field.startswith("net.")
    res = runner.invoke(app, ["retrain", str(tmp_path / "copy"), "--replay"])
    assert res.exit_code == 1
    assert "diverged at epoch 1" in res.output and "pn of PN" in res.output


def test_changed_reward_in_epoch_0_diverges_at_the_first_dqn_update(pepcrl_run, tmp_path):
    # epoch 0's episodes fill G; the first update that reads them is epoch 1's Algorithm 1
    # (the PN scores every entry, and a changed reward changes its entry's score). The
    # last step's reward: it lies in a transition whatever the junction frames are
    copy_run(pepcrl_run, tmp_path / "copy", change=_bump(epoch=0, t=-1))
    report = replay_run(tmp_path / "copy")
    div = report.divergence
    assert div is not None and (div.epoch, div.stage, div.agent) == (1, "update", "pursuer 0")
    assert div.field == "pn_scores" and div.update == 0
    assert report.checkpoint_files_checked == 5 and report.updates_checked == 0


def test_replay_names_the_tensor_of_a_diverging_checkpoint(pepcrl_run, tmp_path):
    # the run's epoch-2 pursuer_1 file (and its logged hash) made to disagree with what
    # the schedule gives: the replay names the epoch, the agent and the first tensor
    from pepcrl_tools.agents.checkpoint import read_state_file, write_state_file

    edited = tmp_path / "edited.ckpt"
    tensors, meta = read_state_file(pepcrl_run / "checkpoints/epoch_00002/pursuer_1.ckpt")
    name = sorted(k for k in tensors if k.startswith("target."))[-1]
    tensors[name] = tensors[name].clone()
    tensors[name].view(-1)[0] += 1.0
    sha = write_state_file(edited, tensors, meta)
    copy = tmp_path / "copy"
    copy_run(pepcrl_run, copy, hashes={(2, 1): sha})
    (copy / "checkpoints/epoch_00002/pursuer_1.ckpt").write_bytes(edited.read_bytes())
    report = replay_run(copy)
    div = report.divergence
    assert div is not None and (div.epoch, div.stage, div.agent, div.field) == (
        2, "checkpoint", "pursuer 1", name,
    )  # fmt: skip
    assert report.checkpoint_files_checked == 10 + 1  # epochs 0, 1 and pursuer 0 of epoch 2


def test_resumed_run_replays(pepcrl_run, tmp_path):
    # the layout `record --resume` leaves after a kill inside epoch 2: the cut file moved
    # to superseded/ (not part of the run) and epoch 2 recorded again in a later part;
    # a second, complete copy of epoch 2's training episodes is told apart by epoch and
    # seed (the later copy is used)
    out = tmp_path / "resumed"
    shutil.copytree(pepcrl_run, out)
    part = out / "part-00002.mcap"
    data = part.read_bytes()
    (out / "superseded").mkdir()
    (out / "superseded" / "part-00002.mcap").write_bytes(data[: len(data) // 2])
    part.rename(out / "part-00003.mcap")
    report = replay_run(out)
    assert report.reproduced and report.checkpoint_files_checked == 15, report


def cut_inside_second_episode(path: Path, kind: str = "train") -> None:
    """Cut a log file inside its second episode of ``kind`` (the first stays complete)."""
    data = path.read_bytes()
    for frac in np.linspace(0.2, 0.98, 40):
        path.write_bytes(data[: int(len(data) * frac)])
        run = open_run(path)
        if [e.kind for e in run.episodes].count(kind) == 1 and any(
            "partial episode" in p for p in run.problems
        ):
            return
    raise AssertionError("no cut point leaves exactly one complete episode")


def test_replay_of_a_run_cut_inside_an_epoch_stops_there(pepcrl_run, tmp_path):
    copy = tmp_path / "cut"
    shutil.copytree(pepcrl_run, copy)
    cut_inside_second_episode(copy / "part-00002.mcap")
    report = replay_run(copy)
    assert report.divergence is None
    assert report.stopped == "epoch 2: training episode 1 is not in the logs"
    assert report.checkpoint_files_checked == 10 and report.epochs_replayed == [0, 1]
    assert any("partial episode" in s for s in report.skipped)
    res = runner.invoke(app, ["retrain", str(copy), "--replay"])
    assert res.exit_code == 1 and "incomplete" in res.output
    assert "skipped" in res.output and "partial episode" in res.output


def test_replay_without_training_episodes_is_exit_2(tmp_path):
    res = runner.invoke(app, ["record", "--map", "tiny", "--scenario", "P3-E1", "--algo", "greedy",
                              "--episodes", "1", "--seed", "1", "--max-steps", "20",
                              "--out", str(tmp_path / "g")])  # fmt: skip
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["retrain", str(tmp_path / "g"), "--replay"])
    assert res.exit_code == 2
    assert "not an online training run" in res.output
    assert np.sum([line.startswith("error") for line in res.output.splitlines()]) == 1


def test_run_resumed_by_record_replays(pepcrl_run, tmp_path):
    # the same through `record --resume`: a kill inside epoch 2 (its part cut, its
    # checkpoint and resume state not yet written), then resumed to the end
    out = tmp_path / "resumed"
    shutil.copytree(pepcrl_run, out)
    cut_inside_second_episode(out / "part-00002.mcap")
    shutil.rmtree(out / "checkpoints" / "epoch_00002")
    (out / "resume" / "epoch_00002.pt").unlink()
    _record(out, "--resume")
    assert (out / "superseded" / "part-00002.mcap").is_file()
    report = replay_run(out)
    assert report.reproduced and report.checkpoint_files_checked == 15, report
