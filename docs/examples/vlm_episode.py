"""A VLM plays one episode through the Python API; then the episode is shown.

    python docs/examples/vlm_episode.py --backend gemini          # with GEMINI_API_KEY set
    python docs/examples/vlm_episode.py --backend vllm --base-url http://127.0.0.1:8000/v1 \
        --model Qwen/Qwen2.5-VL-7B-Instruct

In a notebook, run it cell by cell (the `# %%` markers; edit the defaults in
the first cell): the last cell plays the episode inline, frame by frame.
"""

# %% Which model, which task.
import argparse

from showharness_drake import (VlmSettings, get_task, load_scenario, make_policy, prepare_trial,
                               read_episode, run_episode)

parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
parser.add_argument("--backend", default="gemini", help="a packaged backend profile or a YAML path")
parser.add_argument("--model", help="override the profile's model")
parser.add_argument("--base-url", help="override the profile's base URL")
parser.add_argument("--task", default="block_to_plate")
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--out", default="runs/vlm_example", help="the episode folder")
args, _ = parser.parse_known_args()   # a notebook kernel's own arguments are left alone

# %% One episode: the harness calls the model once per unit and records everything.
scenario = load_scenario("franka_sim")
task = get_task(args.task)
trial = prepare_trial(scenario, task, seed=args.seed)
policy = make_policy("vlm", trial,
                     vlm=VlmSettings(backend=args.backend, model=args.model, base_url=args.base_url))
result = run_episode(trial, policy, out_dir=args.out)
stats = result.policy_stats or {}
print(f"success={result.success} steps={result.steps} reason={result.reason} "
      f"valid_answers={stats.get('valid_answer_rate')} model_calls={stats.get('model_calls')}")

# %% Show it: inline in a notebook, else where the video is.
episode = read_episode(args.out)
try:
    from IPython import get_ipython
except ImportError:
    get_ipython = lambda: None  # noqa: E731
if get_ipython() is not None:
    from IPython.display import HTML, display
    from matplotlib.animation import FuncAnimation
    from matplotlib.figure import Figure

    figure = Figure(figsize=(5, 5))
    axis = figure.subplots()
    axis.axis("off")
    shown = axis.imshow(episode.frame(0, "agentview"))

    def draw(i):
        shown.set_data(episode.frame(i, "agentview") if i < len(episode.steps)
                       else episode.final_frame("agentview"))
        axis.set_title(episode.steps[i]["token"] if i < len(episode.steps) else result.reason)

    animation = FuncAnimation(figure, draw, frames=len(episode.steps) + 1, interval=250)
    display(HTML(animation.to_jshtml()))
else:
    print(f"video: {episode.path / 'video.mp4'}")
