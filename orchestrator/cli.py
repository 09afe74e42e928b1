"""The `evodemo` command line."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from orchestrator.errors import UserError


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line instead of usage plus error."""

    def error(self, message: str):
        raise UserError(f"{self.prog}: {message} (see '{self.prog} --help')")


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative number, got {value}")
    return value


def _positive_int(text: str) -> int:
    value = _non_negative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError("expected a number of at least 1, got 0")
    return value


def _add_env_commands(commands) -> None:
    env = commands.add_parser("env", help="run and plot single episodes of the sorting plant")
    env_commands = env.add_subparsers(dest="env_command", required=True, parser_class=_Parser)
    for name, helptext in (("rollout", "print one episode step by step"), ("plot", "draw one episode")):
        sub = env_commands.add_parser(name, help=helptext)
        sub.add_argument("--seed", type=_non_negative_int, required=True, help="scenario seed")
        sub.add_argument("--policy", choices=["rule-based", "random"], default="rule-based")
        sub.add_argument("--policy-seed", type=_non_negative_int, default=0, help="seed of the random policy")
        sub.add_argument("--steps", type=_positive_int, default=100, help="episode length (default 100)")
        if name == "plot":
            sub.add_argument("-o", "--output", required=True, help="image file to write (.png, .svg, .pdf)")
        sub.set_defaults(handler=_env_rollout if name == "rollout" else _env_plot)


def _env_rollout(args) -> int:
    from envs.params import PlantParams
    from workloads.baselines import make_baseline
    from workloads.episodes import play

    episode = play(make_baseline(args.policy, args.policy_seed), args.seed, steps=args.steps)
    thresholds = np.asarray(PlantParams().thresholds)
    print(f"scenario {args.seed}, policy {args.policy}, {args.steps} steps")
    print(f"{'step':>4} {'mode':>4} {'input A  B  C  D':>17} {'reward':>7}  purity A    B    C    D")
    for t in range(args.steps):
        batch = np.rint(episode.observations[t + 1, 0:4] * 1000).astype(int)
        purities = np.round(episode.observations[t + 1, 20:24] + thresholds, 2)
        print(
            f"{t + 1:>4} {episode.actions[t]:>4}   {batch[0]:>3} {batch[1]:>3} {batch[2]:>3} {batch[3]:>3}"
            f" {episode.rewards[t]:>7.2f}  " + " ".join(f"{p:.2f}" for p in purities)
        )
    print(f"return {episode.episode_return:.2f}")
    return 0


def _env_plot(args) -> int:
    import matplotlib.pyplot as plt

    from workloads.baselines import make_baseline
    from workloads.episodes import play, replay_trace
    from workloads.figures import episode_figure

    episode = play(make_baseline(args.policy, args.policy_seed), args.seed, steps=args.steps)
    observations, trace = replay_trace(args.seed, episode.actions)
    figure = episode_figure(
        observations, trace, episode.rewards, episode.actions, title=f"scenario {args.seed}, {args.policy}"
    )
    try:
        figure.savefig(args.output, dpi=120, bbox_inches="tight")
    except (OSError, ValueError) as error:
        raise UserError(f"evodemo env plot: cannot write {args.output!r}: {error}") from None
    finally:
        plt.close(figure)
    print(f"wrote {args.output} (return {episode.episode_return:.2f})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="evodemo", description="GA demonstrations for RL on the sorting plant, at any scale.")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_env_commands(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.handler(args)
    except UserError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; finished work is kept, rerun the same command to continue", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
