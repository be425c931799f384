"""Examples for every command's --help, in one table (a test parses each one against its command)."""

from __future__ import annotations

import typer

EXAMPLES: dict[str, tuple[str, ...]] = {
    "layouts": ("gamma layouts",),
    "render": ("gamma render --layout coordination_ring --out ring.gif",
               "gamma render --trajectory data/human_test.npz --index 3 --out trial.gif"),
    "demo": ("gamma demo --out out",),
    "run": ("gamma run",
            "gamma run --layout counter_circuit_o_1order --methods FCP,FCP+GAMMA --seeds 5 --out runs/cc",
            "gamma run --out runs/gamma --resume"),
    "grid": ("gamma grid --layouts all --seeds 5 --out runs/grid --resume",
             "gamma grid --layouts cramped_room,forced_coordination --backend ray --address auto --out /shared/grid"),
    "replicate": ("gamma replicate --layout cramped_room --base-seeds 0-9 --out runs/replicated/stage1 --resume",
                  "gamma replicate --base-seeds 0-5 --methods FCP,FCP+GAMMA --vae-schedule official --out runs/rep"),
    "play": ("gamma play --agent zoo:cramped_room/FCP+GAMMA",
             "gamma play --agent runs/gamma/cooperators/fcp-gamma --layout cramped_room"),
    "data verify-human": ("gamma data verify-human",),
    "data convert-human": ("gamma data convert-human --out data",),
    "data info": ("gamma data info data/human_train.npz",),
    "data collect": ("gamma data collect --population runs/fcp --episodes 2000 --out runs/fcp_data.npz",),
    "train selfplay": ("gamma train selfplay --layout cramped_room --seeds 2 --out runs/selfplay",),
    "train fcp": ("gamma train fcp --layout coordination_ring --seeds 8 --heldout 2 --out runs/fcp_ring",
                  "gamma train fcp --out runs/fcp --resume"),
    "train mep": ("gamma train mep --members 4 --alpha 0.01 --out runs/mep",),
    "train comedi": ("gamma train comedi --conventions 4 --out runs/comedi",),
    "train bc": ("gamma train bc --data human:train --layout cramped_room --out runs/bc_cramped",
                 "gamma train bc --data runs/fcp_data.npz --split train --out runs/bc_fcp"),
    "train bc-human": ("gamma train bc-human --layouts cramped_room,coordination_ring --out runs/bc",),
    "train vae": ("gamma train vae --data runs/fcp_data.npz --out runs/vae",
                  "gamma train vae --data runs/fcp_data.npz --kl-target 32 --beta-schedule kl --out runs/vae_kl"),
    "train cooperator": ("gamma train cooperator --partners population:runs/fcp --out runs/coop_fcp",
                         "gamma train cooperator --partners vae:runs/vae --seeds 3 --out runs/coop_gamma"),
    "eval": ("gamma eval --a runs/coop_gamma --b runs/fcp:s3-final --episodes 50",),
    "eval crossplay": ("gamma eval crossplay runs/fcp --episodes 8",),
    "vae finetune": ("gamma vae finetune --vae runs/vae --human-data human:train --mode dft --out runs/vae_dft",),
    "vae eval": ("gamma vae eval --vae runs/vae --validation",
                 "gamma vae eval --vae runs/vae_dft --data human:test --bc runs/bc/cramped_room/bc_train"),
    "vae play": ("gamma vae play --vae runs/vae --population runs/fcp --episodes 8",),
    "vae coverage": ("gamma vae coverage --vae runs/vae --population runs/fcp --human human:test",),
    "vae latent-plot": ("gamma vae latent-plot --vae runs/vae --data runs/fcp_data.npz --out runs/latent.png",),
    "bench env": ("gamma bench env --layouts cramped_room --batches 1,64,1024",),
    "bench train": ("gamma bench train --layouts cramped_room --target 200",),
    "bench data": ("gamma bench data --episodes 100000",),
    "bench cooperator": ("gamma bench cooperator --presets quick,paper",),
    "bench vae": ("gamma bench vae --presets quick,paper --json runs/bench_vae.json",),
    "bench study": ("gamma bench study --games 20", "gamma bench study --games 20 --hostile"),
    "study serve": ("gamma study serve --config study.toml --port 8000",),
    "study export": ("gamma study export --config study.toml --out runs/study_games.npz",),
    "study report": ("gamma study report --config study.toml --out study_report",),
    "zoo list": ("gamma zoo list",),
    "zoo build": ("gamma zoo build --grid runs/grid --out runs/zoo",),
}


def epilog(path: str) -> str:
    return "Examples:\n\n" + "\n\n".join(f"  {line}" for line in EXAMPLES[path])


def add_examples(app: typer.Typer, path: tuple[str, ...] = ()) -> None:
    """Set each command's epilog from EXAMPLES (before typer builds the click commands)."""
    for info in app.registered_commands:
        name = " ".join(path + (info.name or info.callback.__name__.replace("_", "-"),))
        info.epilog = epilog(name)
    for group in app.registered_groups:
        name = " ".join(path + (group.name,))
        if name in EXAMPLES:  # a group that is also a command (gamma eval --a A --b B)
            group.epilog = epilog(name)
        add_examples(group.typer_instance, path + (group.name,))
