"""``ap trials``: the standard sea-trial manoeuvres of the simulated boat (:mod:`.manoeuvres`)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import click

from taichi_ocean.config import ConfigError


def _float_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise click.BadParameter("give at least one number")
    return values


def _boat(boat_path: Path | None, mass_kg: float | None):
    from vessel.config import load_boat_config
    from vessel.trials.manoeuvres import trial_boat

    try:
        return trial_boat(load_boat_config(boat_path), mass_kg)
    except (ConfigError, ValueError, OSError) as exc:
        raise click.ClickException(str(exc)) from None


def _strict(value):
    """``value`` with every non-finite float as None: JSON has no NaN (a figure a run did not
    reach, such as the tactical diameter of a turn short of 180 deg, is null)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(v) for v in value]
    return value


def _emit(
    name: str, rows: list, as_json: bool, plot: Path | None, boat, hs_m: float | None = None
) -> None:
    records = [dataclasses.asdict(r) for r in rows]
    if plot is not None:
        _plot(name, records, plot)
    if as_json:
        click.echo(
            json.dumps(
                _strict(
                    {
                        "trial": name,
                        "boat": boat.name,
                        "mass_kg": boat.mass_kg,
                        "hs_m": hs_m,
                        "rows": records,
                    }
                ),
                indent=2,
                allow_nan=False,
            )
        )
        return
    keys = [k for k, v in records[0].items() if not isinstance(v, dict)]  # tables: --json
    sea = "calm water" if hs_m is None else f"head seas H_s {hs_m:g} m (added figures)"
    click.echo(f"ap trials {name}: {boat.name}, {boat.mass_kg:.0f} kg, {sea}, still air")
    click.echo("  ".join(f"{k:>14}" for k in keys))
    for rec in records:
        click.echo("  ".join(_cell(rec[k]) for k in keys))


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:14.3f}" if math.isfinite(value) else f"{'-':>14}"
    return f"{value!s:>14}"


def _plot(name: str, records: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    if name == "speed":
        ax.plot([r["rpm"] for r in records], [r["speed_kn"] for r in records], "o-")
        ax.set_xlabel("shaft speed (rpm)")
        ax.set_ylabel("steady speed (kn)")
    elif name == "turning":
        for side in ("starboard", "port"):
            rows = [r for r in records if r["side"] == side]
            angles = [r["drive_angle_deg"] for r in rows]
            ax.plot(angles, [r["speed_fraction"] for r in rows], "o-", label=side)
        ax.set_xlabel("drive angle (deg)")
        ax.set_ylabel("steady speed / approach speed")
        ax.legend()
    else:
        keys = [k for k, v in records[0].items() if isinstance(v, float)]
        ax.bar(keys, [records[0][k] for k in keys])
        ax.tick_params(axis="x", labelrotation=30)
    ax.set_title(f"ap trials {name}")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


_COMMON_OPTIONS = (
    click.option(
        "--boat",
        "boat_path",
        type=click.Path(exists=True, dir_okay=False, path_type=Path),
        default=None,
        help="Boat TOML (default: the shipped boat).",
    ),
    click.option(
        "--mass",
        "mass_kg",
        type=float,
        default=None,
        help="Displacement, kg (a load case; inertia scaled alike).",
    ),
    click.option("--json", "as_json", is_flag=True, help="Print JSON."),
    click.option(
        "--plot",
        type=click.Path(dir_okay=False, path_type=Path),
        help="Write a PNG plot of the result here.",
    ),
)


def _common(func):
    for option in reversed(_COMMON_OPTIONS):
        func = option(func)
    return func


def _run(ctx, name: str, trial, boat_path, mass_kg, as_json, plot, *args, hs_m=None) -> None:
    """Build the boat, start Taichi, run ``trial(boat, *args)`` and print (or plot) its rows."""
    boat = _boat(boat_path, mass_kg)
    ctx.obj.init_runtime()
    try:
        result = trial(boat, *args)
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    _emit(name, result if isinstance(result, list) else [result], as_json, plot, boat, hs_m)


def _check_hs(hs_m: float | None) -> None:
    """A one-line error for an ``--hs`` that the head-seas trial cannot realise (before Taichi)."""
    if hs_m is None:
        return
    from vessel.trials.head_seas import check_head_sea, load_head_seas_config

    try:
        check_head_sea(hs_m, load_head_seas_config())
    except (ValueError, ConfigError) as exc:
        raise click.ClickException(str(exc)) from None


@click.group()
def trials() -> None:
    """Standard sea trials of the simulated boat (ITTC 7.5-04-02-01), calm water (speed --hs:
    head seas too), still air."""


@trials.command("speed")
@click.option(
    "--rpms",
    default="600,1000,1500,2000,2500,3000,3500",
    show_default=True,
    help="Shaft speeds of the rows, rpm.",
)
@click.option(
    "--hs",
    "hs_m",
    type=float,
    default=None,
    help="Head seas, significant wave height, m: each row adds its added resistance and impact "
    "accelerations at its calm-water speed (long-crested, toward the boat; docs/physics.md).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the --hs waves.")
@_common
@click.pass_context
def speed(ctx, rpms, hs_m, seed, boat_path, mass_kg, as_json, plot):
    """Speed-power curve: steady straight speed, trim and resistance per rpm."""
    from vessel.trials.manoeuvres import speed_power

    _check_hs(hs_m)
    trial = speed_power
    if hs_m is not None:
        from vessel.trials.head_seas import speed_rows_in_head_seas

        def trial(boat, rpm_list):
            return speed_rows_in_head_seas(boat, speed_power(boat, rpm_list), hs_m, seed)

    _run(ctx, "speed", trial, boat_path, mass_kg, as_json, plot, _float_list(rpms), hs_m=hs_m)


_SPEED_OPTION = click.option(
    "--speed",
    "speed_kn",
    type=float,
    default=None,
    help="Approach speed, kn (default: full rpm); the rpm that holds it comes from a speed run.",
)


def _at_speed(trial, speed_kn: float | None):
    """``trial`` run from a straight approach at ``speed_kn`` (None: full rpm)."""
    if speed_kn is None:
        return trial
    from taichi_ocean.units import knots_to_ms
    from vessel.trials.manoeuvres import rpm_for_speed

    def at_speed(boat, *args):
        speed = knots_to_ms(speed_kn)
        return trial(boat, *args, rpm=rpm_for_speed(boat, speed), approach_speed_ms=speed)

    return at_speed


@trials.command("turning")
@click.option("--angles", default="5,10,20,30", show_default=True, help="Drive angles, deg.")
@_SPEED_OPTION
@_common
@click.pass_context
def turning_cmd(ctx, angles, speed_kn, boat_path, mass_kg, as_json, plot):
    """Turning circles to port and starboard, one per drive angle."""
    from vessel.trials.manoeuvres import turning

    trial = _at_speed(turning, speed_kn)
    _run(ctx, "turning", trial, boat_path, mass_kg, as_json, plot, _float_list(angles))


@trials.command("zigzag")
@click.option("--angles", default="10,20", show_default=True, help="Zig-zag angles, deg.")
@_SPEED_OPTION
@_common
@click.pass_context
def zigzag_cmd(ctx, angles, speed_kn, boat_path, mass_kg, as_json, plot):
    """delta/delta zig-zags: first and second overshoot angles."""
    from vessel.trials.manoeuvres import zigzag

    trial = _at_speed(zigzag, speed_kn)
    _run(ctx, "zigzag", trial, boat_path, mass_kg, as_json, plot, _float_list(angles))


@trials.command("stop")
@_SPEED_OPTION
@_common
@click.pass_context
def stop_cmd(ctx, speed_kn, boat_path, mass_kg, as_json, plot):
    """Crash stop: full astern; track reach, head reach and time."""
    from vessel.trials.manoeuvres import crash_stop

    _run(ctx, "stop", _at_speed(crash_stop, speed_kn), boat_path, mass_kg, as_json, plot)


@trials.command("accel")
@_common
@click.pass_context
def accel_cmd(ctx, boat_path, mass_kg, as_json, plot):
    """Acceleration from rest at full rpm: time to 90 % of the top speed."""
    from vessel.trials.manoeuvres import acceleration

    _run(ctx, "accel", acceleration, boat_path, mass_kg, as_json, plot)
