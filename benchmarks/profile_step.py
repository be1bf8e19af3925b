"""Where the time of one env step (or one PPO update) goes, by source line of jaxdt.

    python benchmarks/profile_step.py                  # SecureUAV-v0, 1024 envs x 20 slots
    python benchmarks/profile_step.py --what ppo       # one PPO training call (1024 envs x 50 steps)
    python benchmarks/profile_step.py --what learner   # the same on a free env: the learner alone
    python benchmarks/profile_step.py --follower static --num-envs 256
    python benchmarks/profile_step.py --quick          # 64 envs, a smoke run

Compiles the jitted program once, runs it once to warm up and once under ``jax.profiler`` (one XLA CPU device, so the
thunks run one after another), then charges each XLA thunk's measured time to the jaxdt source
line that XLA recorded for it (the compiled HLO's stack frames: a fusion is charged to the line of
its root op, so a fused producer's cost appears under its consumer). Reading the trace needs
``xprof`` (``pip install xprof``; not a dependency of jaxdt). Writes
``benchmarks/results/profile_<what>.json`` and ``.png`` (the top source lines).

This is how the step was tuned (docs/PERFORMANCE.md): profile, change one thing, A/B the whole
rollout in one process, keep what is faster.
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")

import argparse  # noqa: E402
import collections  # noqa: E402
import glob  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402

import jax  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
OUT = ROOT / "benchmarks" / "results"


def program(what: str, follower: str, num_envs: int):
    """-> (jitted fn, its args, env steps one call runs)."""
    import jaxdt

    env, params = jaxdt.make("SecureUAV-v0", follower=follower)
    if what == "env":
        from env_throughput import make_rollout

        steps = 20
        keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
        return make_rollout(env, params, num_envs, steps), (keys,), num_envs * steps
    from ppo_throughput import FreeEnv, ppo_config

    from jaxdt.rl.ppo import make_train

    if what == "learner":  # SecureUAV-v0's spaces, a step that does nothing
        env = FreeEnv(env, params)
        params = env.default_params
    cfg = ppo_config(num_envs, 50, 2)
    return (
        jax.jit(make_train(cfg, env, params)),
        (jax.random.PRNGKey(0),),
        cfg.num_updates * cfg.batch_size,
    )


def stack_frames(hlo: str) -> tuple[dict, dict]:
    """Parse the compiled HLO text: -> (instruction name -> stack frame id, frame id -> [file:function:line])."""
    tables = {"FileNames": {}, "FunctionNames": {}, "FileLocations": {}, "StackFrames": {}}
    section = None
    for line in hlo.splitlines():
        if line in tables:
            section = line
            continue
        if section and line[:1].isdigit():
            i, rest = line.split(" ", 1)
            tables[section][int(i)] = (
                rest.strip('"')
                if section in ("FileNames", "FunctionNames")
                else dict((k, int(v)) for k, v in re.findall(r"(\w+)=(\d+)", rest))
            )
        elif section and not line.strip():
            section = None
    files, funcs, locs, frames = (
        tables[k] for k in ("FileNames", "FunctionNames", "FileLocations", "StackFrames")
    )

    def chain(fid: int) -> list[str]:
        out, seen = [], set()
        while fid in frames and fid not in seen:
            seen.add(fid)
            loc = locs[frames[fid]["file_location_id"]]
            out.append(
                f"{files[loc['file_name_id']].split('/')[-1]}:{funcs.get(loc['function_name_id'], '?')}:{loc['line']}"
            )
            fid = (
                frames[fid]["parent_frame_id"] - 1
            )  # 1-based reference to the caller's frame; 0 = none
        return out

    inst = {}
    for line in hlo.splitlines():
        m = re.match(r"\s+(?:ROOT )?%?([\w.\-]+) = .*stack_frame_id=(\d+)", line)
        if m:
            inst[m.group(1)] = int(m.group(2))
    return inst, {fid: chain(fid) for fid in set(inst.values())}


def thunk_times(trace_dir: str) -> collections.Counter:
    """Total duration (µs) of every named XLA thunk in the trace."""
    from xprof.convert import raw_to_tool_data

    path = glob.glob(f"{trace_dir}/plugins/profile/*/*.xplane.pb")[0]
    data, _ = raw_to_tool_data.xspace_to_tool_data([path], "trace_viewer@", {})
    events = json.loads(data.decode() if isinstance(data, bytes) else data)["traceEvents"]
    times = collections.Counter()
    for e in events:
        if e.get("ph") == "X":
            times[e["name"]] += e.get("dur", 0)
    return times


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--what", choices=("env", "ppo", "learner"), default="env")
    ap.add_argument("--follower", default="best_response")
    ap.add_argument("--num-envs", type=int, default=1024)
    ap.add_argument("--quick", action="store_true", help="64 envs (a smoke run)")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    try:
        import xprof  # noqa: F401
    except ImportError:
        sys.exit("profile_step.py reads the trace with xprof: pip install xprof")

    if args.quick:
        args.num_envs = 64
    fn, fn_args, steps = program(args.what, args.follower, args.num_envs)
    # compile once: the executable that is traced is the one whose HLO names the thunks
    compiled = fn.lower(*fn_args).compile()
    jax.block_until_ready(compiled(*fn_args))  # warm-up
    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp)
        jax.block_until_ready(compiled(*fn_args))
        jax.profiler.stop_trace()
        times = thunk_times(tmp)
    inst, chains = stack_frames(compiled.as_text())

    by_line, by_function, total = collections.Counter(), collections.Counter(), 0
    for name, us in times.items():
        if name not in inst:
            continue  # runtime bookkeeping (executor, thread pool), not a thunk of the program
        total += us
        frames = chains[inst[name]]
        by_line[frames[0] if frames else "?"] += us
        for f in {fr.rsplit(":", 1)[0] for fr in frames}:  # a function once, whichever lines
            by_function[f] += us
    res = {
        "what": args.what,
        "follower": args.follower,
        "num_envs": args.num_envs,
        "env_steps": steps,
        "versions": {"jax": jax.__version__},
        "command": "python benchmarks/profile_step.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "thunk_time_s": total / 1e6,
        "us_per_env_step": total / steps,
        "by_line": [
            {"line": k, "share": v / total, "us_per_env_step": v / steps}
            for k, v in by_line.most_common()
        ],
        "by_function": [{"function": k, "share": v / total} for k, v in by_function.most_common()],
    }
    print(
        f"{args.what}: {res['us_per_env_step']:.2f} µs of XLA thunks per env step (under the profiler)"
    )
    for row in res["by_line"][: args.top]:
        print(f"  {100 * row['share']:5.1f}%  {row['us_per_env_step']:6.3f} µs  {row['line']}")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = f"profile_{args.what}" + ("_quick" if args.quick else "")
    (out / f"{name}.json").write_text(json.dumps(res, indent=2))
    plot(res, out / f"{name}.png", args.top)
    print(f"wrote {out / name}.json and .png")
    return res


HARNESS = ("profile_step.py", "env_throughput.py", "ppo_throughput.py")


def plot(res: dict, path: pathlib.Path, top: int) -> None:
    """Two panels: innermost source lines, and functions inclusive of what they call."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = res["by_line"][:top][::-1]
    funcs = [r for r in res["by_function"] if not r["function"].startswith(HARNESS)][:top][::-1]
    fig, ax = plt.subplots(1, 2, figsize=(15, 0.28 * top + 1.4))
    ax[0].barh([r["line"] for r in lines], [100 * r["share"] for r in lines])
    ax[0].set(xlabel="share of the XLA thunk time (%)", title="by source line (a fusion's root)")
    ax[1].barh(
        [r["function"] for r in funcs], [100 * r["share"] for r in funcs], color="tab:orange"
    )
    ax[1].set(xlabel="share of the XLA thunk time (%)", title="by function, inclusive")
    for a in ax:
        a.tick_params(axis="y", labelsize=7)
    fig.suptitle(
        f"{res['what']} ({res['follower']}, {res['num_envs']} envs): {res['us_per_env_step']:.1f} µs / env step"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
