"""`ModelConfig`: which SemARFlow variant to build (one object covers every ablation)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from semarflow_core.errors import InputError

#: Image encoder channels per layer group (level 1 .. 6), as in PWC-lite / ARFlow.
IMAGE_CHANNELS = (16, 32, 64, 96, 128, 192)
#: Semantic encoder channels per layer group (the first `sem_enc_layers` are used).
SEMANTIC_CHANNELS = (16, 32, 64, 96)
NUM_SEMANTIC_CLASSES = 19


@dataclass(frozen=True)
class ModelConfig:
    """Network variant.

    sem_enc_layers: number of semantic-encoder layer groups (1..4) merged into the image
        encoder after that many groups; 0 = no semantic input (baseline / ARFlow).
    learned_upsampler: learned convex x4 output upsampling (SemARFlow) instead of
        bilinear x4 (ARFlow).
    half_res_refiner: a residual refinement of the output flow at 1/2 resolution after
        the upsampler (`refiner.HalfResRefiner`; beyond the paper, off in every released
        variant: docs/method.md, "Half-resolution refinement").
    """

    sem_enc_layers: int = 3
    learned_upsampler: bool = True
    half_res_refiner: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.sem_enc_layers, bool) or not isinstance(self.sem_enc_layers, int):
            raise InputError(f"sem_enc_layers must be an int, got {self.sem_enc_layers!r}")
        if not 0 <= self.sem_enc_layers <= len(SEMANTIC_CHANNELS):
            raise InputError(f"sem_enc_layers must be in 0..4, got {self.sem_enc_layers}")
        if not isinstance(self.learned_upsampler, bool):
            raise InputError(f"learned_upsampler must be a bool, got {self.learned_upsampler!r}")
        if not isinstance(self.half_res_refiner, bool):
            raise InputError(f"half_res_refiner must be a bool, got {self.half_res_refiner!r}")

    @classmethod
    def final(cls) -> ModelConfig:
        """SemARFlow as released: learned upsampler + semantic encoder (k = 3)."""
        return cls(sem_enc_layers=3, learned_upsampler=True)

    @classmethod
    def baseline(cls) -> ModelConfig:
        """The paper's baseline: learned upsampler, no semantic input."""
        return cls(sem_enc_layers=0, learned_upsampler=True)

    @classmethod
    def arflow(cls) -> ModelConfig:
        """ARFlow's PWC-lite: bilinear x4 output upsampling, no semantic input."""
        return cls(sem_enc_layers=0, learned_upsampler=False)

    @classmethod
    def final_refined(cls) -> ModelConfig:
        """`final` with the half-resolution refiner (this project's variant)."""
        return cls(sem_enc_layers=3, learned_upsampler=True, half_res_refiner=True)

    @classmethod
    def from_name(cls, name: str) -> ModelConfig:
        """`final`, `baseline`, `arflow` (the released variants) or `final_refined`."""
        presets = {"final": cls.final, "baseline": cls.baseline, "arflow": cls.arflow,
                   "final_refined": cls.final_refined}
        if name not in presets:
            raise InputError(f"unknown model variant {name!r} (choose from {sorted(presets)})")
        return presets[name]()

    @property
    def uses_semantics(self) -> bool:
        """True when the network takes the two one-hot semantic maps as input."""
        return self.sem_enc_layers > 0

    @property
    def name(self) -> str:
        """Short human-readable variant name (preset name where one matches)."""
        for preset in ("final", "baseline", "arflow", "final_refined"):
            if self == ModelConfig.from_name(preset):
                return preset
        up = "up" if self.learned_upsampler else "bilinear"
        return f"enc{self.sem_enc_layers}-{up}" + ("-refined" if self.half_res_refiner else "")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON / checkpoint friendly). `half_res_refiner` appears only when
        set, so the released variants' dicts (and the checkpoints, run states and engine
        caches keyed on them) stay what they were."""
        d = asdict(self)
        if not self.half_res_refiner:
            del d["half_res_refiner"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        """Inverse of `to_dict`; unknown keys are an error (they would be silently lost)."""
        if not isinstance(d, dict):
            raise InputError(f"model config must be a dict, got {type(d).__name__}")
        unknown = set(d) - {"sem_enc_layers", "learned_upsampler", "half_res_refiner"}
        if unknown:
            raise InputError(f"unknown model config keys: {sorted(unknown)}")
        return cls(**d)
