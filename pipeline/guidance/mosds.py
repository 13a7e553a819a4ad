"""`mosds`: motion-aware score distillation with a diffusers text-to-video model.

The model directory is what `TextToVideoSDPipeline.save_pretrained` writes (the paper uses
ModelScope text-to-video-ms-1.7b): ``unet/`` (UNet3DConditionModel), ``vae/`` (AutoencoderKL),
``text_encoder/`` (CLIPTextModel), ``tokenizer/`` (CLIPTokenizer), ``scheduler/``. Weights are
frozen; on CUDA they run in fp16; nothing is ever downloaded.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
import torch.nn.functional as F

from pipeline.config import GuidanceOptions
from pipeline.errors import InputError
from pipeline.guidance.base import Guidance, GuidanceOutput
from pipeline.guidance import sds

if TYPE_CHECKING:  # the `diffusion` extra, imported when a model is loaded
    from transformers import CLIPTextModel, CLIPTokenizer

_WEIGHT_FILES = {
    "unet": ("diffusion_pytorch_model", ".safetensors", ".bin"),
    "vae": ("diffusion_pytorch_model", ".safetensors", ".bin"),
    "text_encoder": ("model", ".safetensors", ".bin"),
}
_TEXT_ENCODER_ALT = "pytorch_model.bin"


def _weights_variant(folder: Path, stem: str) -> tuple[bool, str | None]:
    """(found, variant): plain, sharded (index json) or fp16-variant weight files."""
    for variant, infix in ((None, ""), ("fp16", ".fp16")):
        for ext in (".safetensors", ".bin"):
            if (folder / f"{stem}{infix}{ext}").is_file() or (folder / f"{stem}{infix}{ext}.index.json").is_file():
                return True, variant
    if stem == "model" and (folder / _TEXT_ENCODER_ALT).is_file():
        return True, None
    return False, None


def check_model_dir(path: Path | str | None) -> dict[str, str | None]:
    """Validate a TextToVideoSDPipeline directory; returns the weight variant of each model.

    Raises `InputError("guidance_unavailable")` naming the path and everything that is missing.
    """
    if path is None or str(path) == "":
        raise InputError("guidance_unavailable", "no text-to-video model configured: set "
                         "S2M_T2V_MODEL_DIR to a local TextToVideoSDPipeline directory", "guidance.backend")
    root = Path(path)
    if not root.is_dir():
        raise InputError("guidance_unavailable", f"text-to-video model directory {root} does not exist",
                         "guidance.backend")
    missing: list[str] = []
    variants: dict[str, str | None] = {}
    for sub in ("unet", "vae", "text_encoder"):
        if not (root / sub / "config.json").is_file():
            missing.append(f"{sub}/config.json")
        found, variant = _weights_variant(root / sub, _WEIGHT_FILES[sub][0])
        if not found:
            missing.append(f"{sub}/{_WEIGHT_FILES[sub][0]}.safetensors")
        variants[sub] = variant
    tok = root / "tokenizer"
    has_bpe_files = (tok / "vocab.json").is_file() and (tok / "merges.txt").is_file()
    if not has_bpe_files and not (tok / "tokenizer.json").is_file():
        missing.append("tokenizer/vocab.json + tokenizer/merges.txt (or tokenizer/tokenizer.json)")
    if not (root / "scheduler" / "scheduler_config.json").is_file():
        missing.append("scheduler/scheduler_config.json")
    if missing:
        raise InputError("guidance_unavailable", f"text-to-video model directory {root} is incomplete; "
                         f"missing: {', '.join(missing)}", "guidance.backend")
    return variants


@dataclass
class T2VModel:
    """The frozen parts of a text-to-video model on one device."""

    unet: Any                             # diffusers' UNet3DConditionModel and AutoencoderKL: its
    vae: Any                              # types do not show their config, encode or __call__
    text_encoder: CLIPTextModel
    tokenizer: CLIPTokenizer
    alphas_cumprod: torch.Tensor          # (num_train_timesteps,) float32 on the CPU
    dtype: torch.dtype
    device: torch.device

    @property
    def num_train_timesteps(self) -> int:
        return len(self.alphas_cumprod)


def _alphas_cumprod(scheduler_dir: Path) -> torch.Tensor:
    from diffusers import DDPMScheduler  # noqa: PLC0415

    config = json.loads((scheduler_dir / "scheduler_config.json").read_text())
    return DDPMScheduler.from_config(config).alphas_cumprod.float()


def load_t2v_model(path: Path | str | None, device: torch.device | str | None = None,
                   dtype: torch.dtype | None = None) -> T2VModel:
    """Load and freeze the model in ``path`` (checked with `check_model_dir` first).

    device defaults to CUDA when present; dtype to fp16 on CUDA and fp32 elsewhere.
    """
    variants = check_model_dir(path)  # refuses a missing path
    root = Path(str(path))
    device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    dtype = dtype or (torch.float16 if device.type == "cuda" else torch.float32)
    try:
        from diffusers import AutoencoderKL, UNet3DConditionModel  # noqa: PLC0415
        from transformers import CLIPTextModel, CLIPTokenizer  # noqa: PLC0415
    except ImportError as exc:  # the `diffusion` extra is not installed
        raise InputError("guidance_unavailable", f"diffusers/transformers are not installed ({exc}); "
                         "install the 'diffusion' extra", "guidance.backend") from None
    common = dict(torch_dtype=dtype, local_files_only=True)
    try:
        unet = UNet3DConditionModel.from_pretrained(root, subfolder="unet", variant=variants["unet"], **common)
        vae = AutoencoderKL.from_pretrained(root, subfolder="vae", variant=variants["vae"], **common)
        text_encoder = CLIPTextModel.from_pretrained(root, subfolder="text_encoder",
                                                     variant=variants["text_encoder"], dtype=dtype,
                                                     local_files_only=True)
        tokenizer = CLIPTokenizer.from_pretrained(root, subfolder="tokenizer", local_files_only=True)
    except (OSError, ValueError, KeyError) as exc:
        raise InputError("guidance_unavailable", f"text-to-video model in {root} could not be loaded: {exc}",
                         "guidance.backend") from None
    frozen: list[torch.nn.Module] = [unet, vae, text_encoder]
    for m in frozen:
        m.requires_grad_(False)
        m.eval()
        m.to(device)
    if hasattr(vae, "enable_gradient_checkpointing"):
        vae.enable_gradient_checkpointing()   # frames → latents is the only part we differentiate
    return T2VModel(unet, vae, text_encoder, tokenizer, _alphas_cumprod(root / "scheduler"), dtype, device)


class MoSDSGuidance(Guidance):
    """Video MoSDS (Animus3D-style): appearance/motion split of the noise residual."""

    name = "mosds"
    needs_frames = True

    def __init__(self, model: T2VModel, options: GuidanceOptions, encode_chunk: int = 4):
        self.model = model
        self.options = options
        self.num_frames = options.guidance_frames
        self.render_size = options.render_size
        self.device = model.device
        self.encode_chunk = encode_chunk
        self._embeddings: dict[str, torch.Tensor] = {}
        if model.device.type != "cuda":
            warnings.warn("MoSDS guidance without CUDA runs the diffusion model on the CPU and is very slow",
                          RuntimeWarning, stacklevel=2)

    def text_embeddings(self, prompt: str) -> torch.Tensor:
        """(2, L, C) [unconditional, prompt] CLIP hidden states, cached per prompt."""
        if prompt not in self._embeddings:
            tok = self.model.tokenizer
            max_len = min(int(tok.model_max_length),
                          int(self.model.text_encoder.config.max_position_embeddings))
            ids = tok(["", prompt], padding="max_length", max_length=max_len, truncation=True,
                      return_tensors="pt").input_ids.to(self.device)
            with torch.no_grad():
                self._embeddings[prompt] = self.model.text_encoder(ids)[0]
        return self._embeddings[prompt]

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) in [0, 1] → latents (1, C, N, h, w) float32, differentiable.

        Frames are resized to ``render_size``², mapped to [−1, 1] and encoded by the frozen VAE
        (its posterior mean, scaled by the VAE's scaling factor), a few frames at a time.
        """
        x = frames.to(self.device)
        if x.shape[-2:] != (self.render_size, self.render_size):
            x = F.interpolate(x, size=(self.render_size, self.render_size), mode="bilinear",
                              align_corners=False)
        x = (x * 2 - 1).to(self.model.dtype)
        scale = float(getattr(self.model.vae.config, "scaling_factor", 0.18215))
        parts = [self.model.vae.encode(x[i:i + self.encode_chunk]).latent_dist.mean
                 for i in range(0, len(x), self.encode_chunk)]
        z = torch.cat(parts).float() * scale                        # (N, C, h, w)
        return z.permute(1, 0, 2, 3)[None]                          # (1, C, N, h, w)

    def predict_noise(self, z_noisy: torch.Tensor, timestep: int, emb: torch.Tensor) -> torch.Tensor:
        """CFG noise prediction ε̂ for (1, C, N, h, w) noisy latents, without gradients."""
        with torch.no_grad():
            inp = torch.cat([z_noisy, z_noisy]).to(self.model.dtype)
            t = torch.full((2,), timestep, device=self.device, dtype=torch.long)
            eps = self.model.unet(inp, t, encoder_hidden_states=emb).sample.float()
        return sds.cfg_combine(eps[:1], eps[1:], self.options.cfg_scale)

    def __call__(self, frames: torch.Tensor | None, prompt: str, generator: torch.Generator,
                 progress: float = 0.0) -> GuidanceOutput:
        if frames is None:
            raise ValueError("MoSDS needs rendered frames")
        z = self.encode(frames)
        opts = self.options
        tau = sds.sample_timestep(self.model.num_train_timesteps, opts.t_min, opts.t_max, generator)
        alpha_bar = float(self.model.alphas_cumprod[tau])
        noise = torch.randn(z.shape, generator=generator, device=generator.device).to(z.device)
        eps = self.predict_noise(sds.add_noise(z.detach(), noise, alpha_bar), tau, self.text_embeddings(prompt))
        grad = sds.mosds_gradient(eps, noise, sds.sds_weight(alpha_bar), opts.lambda_appear, opts.lambda_motion)
        loss = sds.proxy_loss(z, grad)
        return GuidanceOutput(loss, {"timestep": float(tau), "grad_norm": float(grad.norm())})
