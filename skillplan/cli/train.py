"""``skillplan train``: fit a push skill-effect model to a dataset (Sec. 8.5, App. E.3)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skillplan.cli import summaries
from skillplan.cli.common import (
    DeviceOption,
    JsonOption,
    SeedOption,
    app,
    check_device,
    check_device_name,
    check_outputs,
    emit,
    seed_everything,
)


def collect_command(manifest: dict, data: Path) -> str:
    """The ``skillplan collect`` line that regenerates the dataset of ``manifest``."""
    scene = manifest["scene"]
    focus = scene["sampling"].get("focus", 0.0)  # absent from datasets collected before it
    command = (
        f"skillplan collect --out {data} --pushes {manifest['pushes']} "
        f"--shard-size {manifest['shard_size']} --noops {manifest['noops_per_push']} "
        f"--pusher {scene['pusher']} --seed {manifest['seed']}"
    ) + (f" --focus {focus}" if focus else "")
    if "object" in scene:  # a shipped object by name, any other by the dataset's own copy
        from skillplan.skills.data.dataset import OBJECT_FILE
        from skillplan.skills.objects.geometry import shipped_name

        command += f" --object {shipped_name(scene['object']) or data / OBJECT_FILE}"
    return command


@app.command("train")
def train(
    data: Annotated[
        Path, typer.Option("--data", help="Push dataset directory (skillplan collect).")
    ],
    out: Annotated[
        Path, typer.Option("--out", help="Checkpoint (.safetensors); the card goes beside it.")
    ],
    model: Annotated[
        str, typer.Option("--model", help="mdn or regressor.", metavar="mdn|regressor")
    ] = "mdn",
    components: Annotated[
        int | None,
        typer.Option(
            "--components",
            help="Mixture components K (default: 3 for mdn, as shipped; 1 for regressor).",
        ),
    ] = None,
    config: Annotated[
        str | None,
        typer.Option(
            "--config",
            help="A shipped training config by name (mdn3, tiny, ...) or a TOML path "
            "(default: the shipped config of the architecture, mdnK or regressor).",
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite an existing checkpoint.")
    ] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    seed: SeedOption = 0,
    device: DeviceOption = "cpu",
    json_path: JsonOption = None,
) -> None:
    """Train an SE(3) mixture density network or a point regressor; write safetensors + card.

    With only --data and --out it follows the recipe of the shipped model (a
    3-component MDN, config mdn3).

    Examples:

      skillplan train --data /tmp/push-60kf --out data/models/push-mdn3.safetensors

      skillplan train --data /tmp/push-40k --model mdn --components 1
      --config mdn1 --out /tmp/mdn1.safetensors --json mdn1.json

      skillplan train --data /tmp/push-40k --model regressor
      --config regressor --out /tmp/reg.safetensors --force
    """
    from skillplan._paths import TRAINING_DIR
    from skillplan.skills.model.card import card_path
    from skillplan.skills.model.spec import ModelSpec
    from skillplan.skills.model.train_config import load_config

    if components is None:
        components = 1 if model == "regressor" else 3
    if config is None:  # the shipped config of the architecture, where there is one
        name = "regressor" if model == "regressor" else f"mdn{components}"
        config = name if (TRAINING_DIR / f"{name}.toml").is_file() else None
    options, train_config = load_config(config)
    spec = ModelSpec(kind=model, components=components, **options)
    check_device_name(device)
    if out.suffix != ".safetensors":
        raise ValueError(f"--out must name a .safetensors file, got {out}")
    for path in (out, card_path(out)):
        if path.exists() and not force:
            raise ValueError(f"{path} exists; pass --force to overwrite it")
    check_outputs({"--out": out, "the card of --out": card_path(out), "--json": json_path})
    from skillplan.skills.data.dataset import read_manifest  # NumPy, not torch

    manifest = read_manifest(data)
    from skillplan.skills.model.checkpoint import save_model
    from skillplan.skills.model.train import train as run_train

    dev = check_device(device)
    seed_everything(seed)
    trained, report = run_train(data, spec, train_config, seed=seed, device=dev, progress=progress)
    command = (
        f"skillplan train --data {data} --model {model} --components {components}"
        + (f" --config {config}" if config is not None else "")
        + f" --out {out} --seed {seed}"
    )
    report["commands"] = {"collect": collect_command(manifest, data), "train": command}
    report["checkpoint"] = str(out)
    report["card"] = str(card_path(out))
    card = save_model(trained, out, report)
    emit(card, json_path, summaries.train(card))
