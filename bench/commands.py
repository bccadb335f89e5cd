"""The `ap bench` click group; each benchmark is one command beside its module in bench/."""

import json

import click


@click.group()
def bench() -> None:
    """Benchmarks: medians and ratios against a reference measured in the same run."""


def _parse_sizes(
    ctx: click.Context, param: click.Parameter, value: str | None
) -> tuple[tuple[int, int], ...] | None:
    """``"64x64,4x256"`` -> ((64, 64), (4, 256)): B grids of N x N points each."""
    if value is None:
        return None
    sizes = []
    for item in value.split(","):
        parts = item.strip().lower().split("x")
        try:
            batch, n = (int(p) for p in parts)
        except ValueError:
            raise click.BadParameter(f"{item.strip()!r} is not BxN (e.g. 64x128)") from None
        if batch < 1 or n < 2 or n & (n - 1):
            raise click.BadParameter(f"{item.strip()!r}: need B >= 1 and N a power of two >= 2")
        sizes.append((batch, n))
    return tuple(sizes)


@bench.command("ocean")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
@click.option(
    "--repeats",
    type=click.IntRange(min=1),
    default=None,
    help="Timed calls per median [default: 15].",
)
@click.option(
    "--sizes",
    callback=_parse_sizes,
    default=None,
    help="FFT sizes as comma-separated BxN (B grids of N x N), e.g. 64x64,4x256.",
)
@click.option(
    "--ocean/--no-ocean",
    "with_ocean",
    default=True,
    show_default=True,
    help="Also time the full ocean update for G = 1, 8, 64 sea states.",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="TOML file overriding bench.ocean.OceanBenchConfig fields.",
)
@click.pass_context
def ocean(
    ctx: click.Context,
    as_json: bool,
    repeats: int | None,
    sizes: tuple[tuple[int, int], ...] | None,
    with_ocean: bool,
    config_path: str | None,
) -> None:
    """Taichi 2D FFT vs numpy.fft.fft2 (and torch.fft on CUDA), and the ocean update time."""
    import dataclasses

    # taichi_ocean.runtime sends Taichi's banners to stderr, so stdout holds only the report.
    ctx.obj.init_runtime()
    from bench import ocean as ocean_bench

    config = ocean_bench.load_config(config_path)
    overrides = {}
    if repeats is not None:
        overrides["repeats"] = repeats
    if sizes is not None:
        overrides["fft_sizes"] = sizes
    config = dataclasses.replace(config, **overrides)
    report = ocean_bench.run(config, with_ocean=with_ocean)
    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=2))
    else:
        click.echo(ocean_bench.format_report(report))


def _parse_boats(
    ctx: click.Context, param: click.Parameter, value: str | None
) -> tuple[int, ...] | None:
    """``"1,64,1024"`` -> (1, 64, 1024)."""
    if value is None:
        return None
    try:
        boats = tuple(int(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter(
            f"{value!r} is not a comma-separated list of boat counts"
        ) from None
    if not boats or min(boats) < 1:
        raise click.BadParameter(f"{value!r}: every boat count must be >= 1")
    return boats


@bench.command("vessel")
@click.option(
    "--boats",
    callback=_parse_boats,
    default=None,
    help="Boat counts, comma-separated [default: 1,64,1024,4096].",
)
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
@click.option(
    "--repeats",
    type=click.IntRange(min=1),
    default=None,
    help="Timed samples per median [default: 5].",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="TOML file overriding bench.vessel.VesselBenchConfig fields.",
)
@click.pass_context
def vessel(
    ctx: click.Context,
    boats: tuple[int, ...] | None,
    as_json: bool,
    repeats: int | None,
    config_path: str | None,
) -> None:
    """Vessel simulator: boat-steps/s, triangles/s, launches, memory; NumPy reference ratio."""
    import dataclasses

    ctx.obj.init_runtime()
    from bench import vessel as vessel_bench

    config = vessel_bench.load_config(config_path)
    overrides = {k: v for k, v in (("boats", boats), ("repeats", repeats)) if v is not None}
    report = vessel_bench.run(dataclasses.replace(config, **overrides))
    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=2))
    else:
        click.echo(vessel_bench.format_report(report))
