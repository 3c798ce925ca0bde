"""The fine-tuned mode's honest end-to-end check on CPU: record oracle
demonstrations of block_to_plate in Drake, train a tiny randomly initialised
Qwen3.5-architecture VLM on them (the same `train` as `showharness train`),
then drive the robot closed loop with it on unseen seeds, next to the random
policy. Prints samples, training time, held-out token and unit accuracy,
closed-loop success and mean steps; with --dagger-seeds, DAgger rounds
(the ft policy drives on seeds of its own, the oracle labels its states, a
fresh model trains on both) and their closed loops. With
--vision-pretrain-epochs the vision tower and projector first learn, from
the views, where the block and the plate are relative to the tool (recorded
with the bench's demonstrations). Finished stages (demonstrations, training
runs, labels, closed loops) are kept and reused by a later call.

    # runs 1-2 and 10-11 of docs/finetune.md (one core: taskset -c 0); run 12 adds
    # --dagger-learning-rate 1e-3 --dagger-epochs 6 to the third; runs 1-12 predate
    # the dt_bias initialisation and the clipping: add --no-dt-init --max-grad-norm 0:
    nice .venv/bin/python bench/bench_ft_tiny.py --demos 20 --epochs 6 --hidden 64 --trials 10
    nice .venv/bin/python bench/bench_ft_tiny.py --demos 20 --epochs 6 --hidden 64 --trials 10 \
        --image-size 128 --train-vision
    nice .venv/bin/python bench/bench_ft_tiny.py --demos 20 --epochs 8 --hidden 64 --layers 8 \
        --image-size 128 --train-vision --trials 10 --dagger-seeds 10 --dagger-expert-share 0.5
    # runs 17-18 (session 5): vision pretraining, 2 of 4 layers full attention, batch 4, a DAgger
    # round; runs 19-20: --demos 60 --epochs 8
    taskset -c 0 nice -n 5 .venv/bin/python bench/bench_ft_tiny.py --demos 20 --epochs 10 --hidden 64 \
        --image-size 128 --train-vision --trials 10 --vision-pretrain-epochs 10 --full-attention-every 2 \
        --batch-size 4 --learning-rate 1e-3 --dagger-seeds 10 --dagger-expert-share 0.5
    # runs 22-23 (session 6): fine-step demonstrations, no recent moves in the prompt, the
    # pretrained vision tower kept frozen, a DAgger round on placements of its own; runs 24-25:
    # --history-length 1 --dagger-epochs 2; runs 26-27: that with --dagger-expert-share 0
    # --dagger-rounds 2
    taskset -c 0 nice -n 5 .venv/bin/python bench/bench_ft_tiny.py --fine-only --demos 60 --epochs 4 \
        --hidden 64 --image-size 128 --trials 10 --vision-pretrain-epochs 10 --full-attention-every 2 \
        --batch-size 4 --learning-rate 1e-3 --history-length 0 --dagger-seeds 20 --dagger-first-seed 100 \
        --dagger-epochs 3
    # session 7: the vision pretraining alone (its held-out error per axis, in cm), the targets
    # clipped to +-3 cm; run 28: the runs 22-23 command above with --vision-pretrain-clip 0.03
    taskset -c 1 nice -n 5 .venv/bin/python bench/bench_ft_tiny.py --fine-only --demos 60 --hidden 64 \
        --image-size 128 --full-attention-every 2 --batch-size 4 --vision-pretrain-epochs 10 \
        --vision-pretrain-clip 0.03 --vision-pretrain-only
    # a pilot: wider vision tower, 64 tokens per 128 px view, training only
    nice .venv/bin/python bench/bench_ft_tiny.py --demos 20 --epochs 4 --hidden 64 --image-size 128 \
        --train-vision --vision-depth 2 --vision-hidden 64 --patch-size 8 --trials 0
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> None:
    from showharness_drake.train.policy import DECODINGS
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demos", type=int, default=30, help="oracle demonstrations (seeds 0..N-1)")
    parser.add_argument("--piper-demos", type=int, default=0,
                        help="also co-train on this many Piper demonstrations (diagrams/piper_sim.yaml)")
    parser.add_argument("--fine-only", action="store_true",
                        help="the oracle demonstrates (and labels) every move at the fine step, as "
                             "the paper's demonstrations do (2 cm units); the ft policy then moves "
                             "2 cm too (without it: 4 cm coarse moves with a fine last step, which "
                             "a policy with one step size overshoots)")
    parser.add_argument("--max-steps", type=int, default=0,
                        help="the episodes' unit cap (0: the task's 50, or 100 with --fine-only, "
                             "whose demonstrations take 43-74 units)")
    parser.add_argument("--decoding", choices=DECODINGS, default="score",
                        help="the ft policy's decoding in the closed loops and DAgger rounds "
                             "(sample: each unit drawn by its probability)")
    parser.add_argument("--trials", type=int, default=20, help="closed-loop trials on unseen seeds (0: train only)")
    parser.add_argument("--epochs", type=float, default=20)
    parser.add_argument("--hidden", type=int, default=128)
    parser.add_argument("--layers", type=int, default=4)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--lora-rank", type=int, default=64)
    parser.add_argument("--learning-rate", type=float, default=2e-3)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--history-length", type=int, default=5)
    parser.add_argument("--vision-depth", type=int, default=1, help="vision tower layers")
    parser.add_argument("--vision-hidden", type=int, default=32, help="vision tower width")
    parser.add_argument("--patch-size", type=int, default=16,
                        help="vision patch size in px (merged 2 x 2: a 128 px view at 16 gives "
                             "16 tokens, at 8 gives 64)")
    parser.add_argument("--train-vision", action="store_true",
                        help="train the random vision tower and projector in full too")
    parser.add_argument("--full-attention-every", type=int, default=4,
                        help="a full-attention layer every N layers (4: Qwen3.5's 3:1; 2: one to one)")
    parser.add_argument("--no-dt-init", action="store_true",
                        help="keep transformers' dt_bias = 1 in the linear-attention layers "
                             "(runs 1-12) instead of Mamba-2's initialisation")
    parser.add_argument("--max-grad-norm", type=float, default=1.0, help="gradient clipping (0: off)")
    parser.add_argument("--vision-pretrain-epochs", type=int, default=0,
                        help="first pretrain the vision tower and projector this many epochs to "
                             "regress the block's and the plate's position relative to the tool "
                             "from the views (recorded with the demonstrations)")
    parser.add_argument("--vision-pretrain-lr", type=float, default=1e-3)
    parser.add_argument("--vision-pretrain-clip", type=float, default=0.0,
                        help="clip each relative position to +-this many metres first, so that the "
                             "error counts near the object (0: off)")
    parser.add_argument("--vision-pretrain-only", action="store_true",
                        help="stop after the vision pretraining (its held-out error per axis)")
    parser.add_argument("--dagger-seeds", type=int, default=0,
                        help="then DAgger: in each round the ft policy drives on this many seeds "
                             "(see --dagger-first-seed), the oracle labels its states, a fresh model "
                             "trains on the demonstrations and every round's labels")
    parser.add_argument("--dagger-first-seed", type=int, default=0,
                        help="round r drives on seeds S+(r-1)N..S+rN-1 (N: --dagger-seeds; the default "
                             "0 drives round 1 on the demonstrations' own seeds, as runs 11-20 did; "
                             "--dagger-first-seed 100 gives every round placements no demonstration has)")
    parser.add_argument("--dagger-rounds", type=int, default=1,
                        help="DAgger rounds: each relabels the states of the previous round's policy")
    parser.add_argument("--dagger-expert-share", type=float, default=0.5,
                        help="share of the DAgger round's translations the oracle executes (beta)")
    parser.add_argument("--dagger-learning-rate", type=float, default=0,
                        help="the DAgger round's lr (0: --learning-rate)")
    parser.add_argument("--dagger-epochs", type=float, default=0, help="the DAgger round's epochs (0: --epochs)")
    parser.add_argument("--work", default="runs/bench_ft_tiny", help="demos, checkpoint, run, episodes")
    args = parser.parse_args()
    if (args.vision_pretrain_only or args.vision_pretrain_clip) and not args.vision_pretrain_epochs:
        parser.error("--vision-pretrain-only and --vision-pretrain-clip need --vision-pretrain-epochs")

    import torch
    torch.set_num_threads(1)
    from showharness_drake.agent.minimal_prompt import BASE_ACTIONS, minimal_prompt
    from showharness_drake.agent.policies import RandomPolicy
    from showharness_drake.episode import run_episode
    from showharness_drake.policy_registry import OracleOptions, make_policy
    from showharness_drake.paths import DEFAULT_SCENARIO, DIAGRAMS_DIR
    from showharness_drake.scenario import load_scenario
    from showharness_drake.tasks import get_task
    from showharness_drake.tasks.trial import prepare_trial
    from showharness_drake.train.config import TrainConfig
    from showharness_drake.train.loop import train
    from showharness_drake.train.model import write_tiny_checkpoint
    from showharness_drake.train.policy import FtPolicy

    work = Path(args.work)
    scenario = load_scenario(DEFAULT_SCENARIO)
    task = get_task("block_to_plate")
    if args.max_steps or args.fine_only:
        task = dataclasses.replace(task, max_steps=args.max_steps or 100)
    oracle = OracleOptions(fine_only=args.fine_only)
    demos = work / ("demos_fine" if args.fine_only else "demos")
    piper_demos = work / ("demos_piper_fine" if args.fine_only else "demos_piper")
    start = time.perf_counter()
    for seed in range(args.demos):
        folder = demos / f"seed{seed:03d}"
        if not (folder / "metadata.json").exists():
            trial = prepare_trial(scenario, task, seed=seed)
            run_episode(trial, WithToolRelativePositions(make_policy("oracle", trial, oracle)), folder)
    piper = load_scenario(DIAGRAMS_DIR / "piper_sim.yaml") if args.piper_demos else None
    for seed in range(args.piper_demos):
        folder = piper_demos / f"seed{seed:03d}"
        if not (folder / "metadata.json").exists():
            trial = prepare_trial(piper, task, seed=seed)
            run_episode(trial, make_policy("oracle", trial, oracle), folder)
    print(f"demonstrations: {args.demos} Franka, {args.piper_demos} Piper in "
          f"{time.perf_counter() - start:.0f}s", flush=True)

    units = BASE_ACTIONS + ("ROTATE_CCW", "ROTATE_CW")
    texts = [minimal_prompt(task.instruction, ["MV_FWD", "GRASP"], units)] * 20 + list(units)
    # One folder per shape: a run's ft_config.json names its base checkpoint.
    shape = (f"h{args.hidden}_l{args.layers}_vd{args.vision_depth}_vh{args.vision_hidden}"
             f"_p{args.patch_size}" + (f"_fa{args.full_attention_every}" if args.full_attention_every != 4 else "")
             + ("" if args.no_dt_init else "_dt"))
    checkpoint = write_tiny_checkpoint(work / f"tiny_{shape}", texts, hidden=args.hidden,
                                       layers=args.layers, vision_depth=args.vision_depth,
                                       vision_hidden=args.vision_hidden, patch_size=args.patch_size,
                                       full_attention_every=args.full_attention_every,
                                       mamba_dt_init=not args.no_dt_init)
    holdout_fraction = 0.1
    if args.vision_pretrain_epochs:
        checkpoint = vision_pretrained(checkpoint, demos, args, holdout_fraction)
        report_vision_pretraining(checkpoint)
        if args.vision_pretrain_only:
            return
    run = work / (f"run_{shape}_i{args.image_size}_e{args.epochs:g}_lr{args.learning_rate:g}"
                  f"_r{args.lora_rank}_b{args.batch_size}_hl{args.history_length}"
                  f"_d{args.demos}p{args.piper_demos}{'_v' if args.train_vision else ''}"
                  + (f"_vp{args.vision_pretrain_epochs}" if args.vision_pretrain_epochs else "")
                  + (f"_vc{args.vision_pretrain_clip:g}" if args.vision_pretrain_clip else "")
                  + (f"_g{args.max_grad_norm:g}" if args.max_grad_norm != 1.0 else "")
                  + ("_fine" if args.fine_only else "")
                  + (f"_cap{args.max_steps}" if args.max_steps else ""))
    data = [str(demos)] + ([str(piper_demos)] if args.piper_demos else [])
    config = TrainConfig(model=str(checkpoint), data=data, out=str(run),
                         epochs=args.epochs, learning_rate=args.learning_rate, batch_size=args.batch_size,
                         grad_accum=1, lora_rank=args.lora_rank, lora_alpha=args.lora_rank,
                         lora_dropout=0.0, image_size=args.image_size,
                         history_length=args.history_length, holdout_fraction=holdout_fraction,
                         max_grad_norm=args.max_grad_norm,
                         modules_to_save=["lm_head", "embed_tokens"] + (["visual"] if args.train_vision else []),
                         save_steps=10_000)
    report_training(train(config, resume=(run / "metrics.jsonl").exists()), config, run)
    if not args.trials:
        return
    seeds = range(1000, 1000 + args.trials)          # never in the demonstrations
    tag = "" if args.decoding == "score" else f"-{args.decoding}"
    closed_loop("ft" + tag, lambda: FtPolicy(run, device="cpu", decoding=args.decoding),
                run, scenario, task, seeds)
    closed_loop("random", lambda: RandomPolicy(0), run, scenario, task, seeds)
    if not args.dagger_seeds:
        return

    # DAgger: in each round the newest ft policy drives on the round's
    # seeds, the oracle labels every state it visits, and a fresh model
    # trains on the demonstrations plus every round's labels so far.
    rate, epochs = args.dagger_learning_rate or args.learning_rate, args.dagger_epochs or args.epochs
    share = args.dagger_expert_share
    first = run.with_name(run.name + f"_dagger{args.dagger_seeds}_b{share:g}"
                          + (f"_s{args.dagger_first_seed}" if args.dagger_first_seed else "")
                          + ("" if args.decoding == "score" else f"_{args.decoding}")
                          + (f"_lr{rate:g}_e{epochs:g}" if (rate, epochs) != (args.learning_rate, args.epochs) else ""))
    all_labels, driver = [], run
    for round_ in range(1, args.dagger_rounds + 1):
        all_labels.append(relabel(driver, round_, args, scenario, task))
        learner = first if round_ == 1 else first.with_name(first.name + f"_round{round_}")
        config = dataclasses.replace(config, data=data + [str(l) for l in all_labels], out=str(learner),
                                     learning_rate=rate, epochs=epochs)
        report_training(train(config, resume=(learner / "metrics.jsonl").exists()), config, learner)
        closed_loop(("ft+dagger" if round_ == 1 else f"ft+dagger{round_}") + tag,
                    lambda: FtPolicy(learner, device="cpu", decoding=args.decoding),
                    learner, scenario, task, seeds)
        driver = learner


def relabel(driver: Path, round_: int, args, scenario, task) -> Path:
    """One DAgger round's labels: `driver`'s ft policy drives on the round's
    seeds, the oracle labels each state (kept: a later call reuses them)."""
    from showharness_drake.episode import run_episode
    from showharness_drake.policy_registry import OracleOptions, make_policy
    from showharness_drake.tasks.trial import prepare_trial
    from ft_dagger import RelabellingPolicy          # beside this file
    from showharness_drake.train.policy import FtPolicy
    share = args.dagger_expert_share
    first = args.dagger_first_seed + (round_ - 1) * args.dagger_seeds
    labels = driver / (f"dagger_b{share:g}" + (f"_s{first}_n{args.dagger_seeds}" if first else "")
                       + ("" if args.decoding == "score" else f"_{args.decoding}")) / "labels.jsonl"
    if labels.exists():
        return labels
    started = time.perf_counter()
    partial = labels.with_suffix(".partial")
    partial.unlink(missing_ok=True)
    visited = agreed = 0
    prefix = "dagger" if round_ == 1 else f"dagger{round_}"     # episode names unique across rounds
    for seed in range(first, first + args.dagger_seeds):
        trial = prepare_trial(scenario, task, seed=seed)
        policy = RelabellingPolicy(FtPolicy(driver, device="cpu", decoding=args.decoding),
                                   make_policy("oracle", trial, OracleOptions(fine_only=args.fine_only)),
                                   partial, f"{prefix}_seed{seed:03d}", expert_share=share, seed=seed)
        run_episode(trial, policy, None)
        visited, agreed = visited + policy.relabelled, agreed + policy.agreed
    partial.rename(labels)
    print(f"dagger round {round_}: {visited} states relabelled on seeds {first}-{first + args.dagger_seeds - 1}, "
          f"the ft policy agreed with the oracle on {100 * agreed / max(visited, 1):.1f} %, "
          f"{time.perf_counter() - started:.0f}s", flush=True)
    return labels


class WithToolRelativePositions:
    """The oracle, whose every decision also notes (in steps.jsonl's `info`)
    where the block and the plate are relative to the tool, from the
    simulator's ground truth: the targets of --vision-pretrain-epochs. Only
    the bench's own demonstrations carry them; the dataset format is as
    ever."""

    def __init__(self, oracle):
        self._oracle = oracle

    def __getattr__(self, name):
        return getattr(self._oracle, name)

    def decide(self, observation):
        decision = self._oracle.decide(observation)
        tool = observation.proprio.ee_pose.translation()
        relative = {body: (observation.privileged[body].translation() - tool).round(4).tolist()
                    for body in TRACKED_BODIES}
        return dataclasses.replace(decision, info={**decision.info, "relative_to_tool": relative})


TRACKED_BODIES = ("block::block", "plate::plate")


def vision_pretrained(checkpoint: Path, root: Path, args, holdout_fraction: float) -> Path:
    """The tiny checkpoint with its vision tower and projector pretrained to
    regress the tracked bodies' positions relative to the tool from the
    views of every demonstration step; the same episodes are held out as in
    the unit training (same split, same seed)."""
    from showharness_drake.agent.minimal_prompt import VIEW_ORDER
    from showharness_drake.data.episodes import find_episodes
    from showharness_drake.train.samples import load_dataset, split_by_episode
    from ft_vision_pretrain import ViewTarget, pretrain_vision   # beside this file
    out = checkpoint.with_name(checkpoint.name + f"_vp{args.vision_pretrain_epochs}_i{args.image_size}"
                               f"_lr{args.vision_pretrain_lr:g}_d{args.demos}"
                               + ("_fine" if args.fine_only else "")
                  + (f"_cap{args.max_steps}" if args.max_steps else "")
                  + (f"_clip{args.vision_pretrain_clip:g}" if args.vision_pretrain_clip else ""))
    if (out / "vision_pretrain.json").exists():
        return out
    items = []
    for episode in find_episodes(root):
        views = [v for v in VIEW_ORDER if v in episode.views]
        for row in episode.steps:
            relative = row.get("info", {}).get("relative_to_tool")
            if relative is None:
                raise SystemExit(f"error: {episode.path} has no relative_to_tool in its steps: "
                                 f"recorded before --vision-pretrain-epochs existed; delete {root}")
            items.append(ViewTarget(tuple(episode.frame_path(row, v) for v in views),
                                    tuple(x for body in TRACKED_BODIES for x in relative[body]),
                                    f"{root.name}/{episode.path.relative_to(root)}"))
    # The unit training holds out whole episodes by this very split: check
    # that no held-out episode's frames are pretrained on.
    held_units = {s.episode for s in split_by_episode(load_dataset([root]).samples, holdout_fraction, 0)[1]}
    held_views = {i.episode for i in split_by_episode(items, holdout_fraction, 0)[1]}
    assert held_units == held_views, (held_units, held_views)
    started = time.perf_counter()
    rows = pretrain_vision(checkpoint, out, items, args.image_size, args.vision_pretrain_epochs,
                           learning_rate=args.vision_pretrain_lr, batch_size=args.batch_size,
                           holdout_fraction=holdout_fraction,
                           target_clip=args.vision_pretrain_clip or None)
    print(f"vision pretraining: {len(items)} steps' views, {args.vision_pretrain_epochs} epochs, "
          f"held-out error {rows[-1].get('held_out_loss', float('nan')):.3f} of the mean's, "
          f"{time.perf_counter() - started:.0f}s", flush=True)
    return out


def report_vision_pretraining(pretrained: Path) -> None:
    """The held-out root-mean-square error of each relative position, in cm."""
    last = json.loads((pretrained / "vision_pretrain.json").read_text())["epochs"][-1]
    if "held_out_rms" in last:
        rms = iter(last["held_out_rms"])
        print("vision pretraining held-out RMS error (x, y, z): " + "; ".join(
            f"{body.split('::')[0]} " + ", ".join(f"{100 * next(rms):.1f}" for _ in "xyz") + " cm"
            for body in TRACKED_BODIES), flush=True)


def report_training(result, config, run: Path) -> None:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    evaluations = [r for r in rows if "token_accuracy" in r]   # also for a finished, resumed run
    last = evaluations[-1]
    print("held-out unit accuracy per epoch: " + ", ".join(
        f"{r['epoch']:.0f}: {100 * r['unit_accuracy']:.1f} %" for r in evaluations))
    print(f"samples: {result.samples} train, {result.held_out} held out; training "
          f"{result.seconds:.0f}s (this call) for {result.steps} steps "
          f"({result.seconds / max(result.steps, 1):.2f} s per step); held-out token accuracy "
          f"{100 * last['token_accuracy']:.1f} %, unit accuracy "
          f"{100 * last['unit_accuracy']:.1f} %", flush=True)
    report_view_reliance(config, run)


def report_view_reliance(config, run: Path) -> None:
    """How much the model reads the views: the held-out scores again with each
    sample's views swapped for another held-out sample's (its own recent
    moves kept). Equal scores: the views do not steer it."""
    import random
    import torch
    from showharness_drake.train.loop import evaluate
    from showharness_drake.train.policy import _load
    from showharness_drake.train.samples import load_dataset, split_by_episode
    actions = tuple(json.loads((run / "ft_config.json").read_text())["actions"])
    _, held_out = split_by_episode(load_dataset(config.data, config.history_length).samples,
                                   config.holdout_fraction, config.seed)
    others = held_out[:]
    random.Random(0).shuffle(others)
    swapped = [dataclasses.replace(s, images=o.images) for s, o in zip(held_out, others)]
    model, processor = _load(str(run), "cpu")
    own, other = (evaluate(model, processor, samples, actions, config.batch_size, torch.device("cpu"), False)
                  for samples in (held_out, swapped))
    print(f"views swapped between held-out samples: unit accuracy {100 * own['unit_accuracy']:.1f} -> "
          f"{100 * other['unit_accuracy']:.1f} %, loss {own['loss']:.3f} -> {other['loss']:.3f}", flush=True)


def closed_loop(name: str, make, run: Path, scenario, task, seeds) -> None:
    """Episodes on `seeds`, summarised; a later bench call on the same run
    and seeds prints the saved summary instead of driving them again."""
    from showharness_drake.episode import run_episode
    from showharness_drake.tasks.trial import prepare_trial
    summary = run / "episodes" / name / "summary.json"
    if summary.exists() and json.loads(summary.read_text())["seeds"] == list(seeds):
        print(json.loads(summary.read_text())["line"] + " (saved)", flush=True)
        return
    successes, steps, decision = 0, [], []
    started = time.perf_counter()
    for seed in seeds:
        policy = make()
        folder = run / "episodes" / name / f"seed{seed}"
        if (folder / "steps.jsonl").exists():
            shutil.rmtree(folder)
        outcome = run_episode(prepare_trial(scenario, task, seed=seed), policy, folder)
        successes += outcome.success
        steps.append(outcome.steps)
        if hasattr(policy, "stats") and policy.stats()["mean_decision_s"]:
            decision.append(policy.stats()["mean_decision_s"])
    latency = f", {1000 * sum(decision) / len(decision):.0f} ms per decision" if decision else ""
    line = (f"{name}: closed-loop success {successes}/{len(seeds)} "
            f"({100 * successes / len(seeds):.0f} %), mean steps {sum(steps) / len(steps):.1f}"
            f"{latency}, {time.perf_counter() - started:.0f}s")
    print(line, flush=True)
    summary.write_text(json.dumps({"seeds": list(seeds), "successes": successes, "steps": steps,
                                   "line": line}))

if __name__ == "__main__":
    main()
