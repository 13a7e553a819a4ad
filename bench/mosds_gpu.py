"""One MoSDS iteration at the paper's scale, on CUDA: a UNet3D of ModelScope
text-to-video-ms-1.7b's shape (random weights: same shapes, same cost), the Stable-Diffusion VAE
and an OpenCLIP-H-sized text encoder, fp16, 16 frames rendered at 256×256 through the
differentiable rasterizer, full backward to the skeleton. Prints seconds per iteration and peak
GPU memory. On a machine without CUDA it says so and exits 0.

    .venv/bin/python bench/mosds_gpu.py [--iterations 4] [--frames 16] [--size 256]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# text-to-video-ms-1.7b component shapes (its config.json files)
UNET = dict(sample_size=32, in_channels=4, out_channels=4, layers_per_block=2,
            block_out_channels=(320, 640, 1280, 1280), attention_head_dim=64, cross_attention_dim=1024,
            down_block_types=("CrossAttnDownBlock3D",) * 3 + ("DownBlock3D",),
            up_block_types=("UpBlock3D",) + ("CrossAttnUpBlock3D",) * 3, norm_num_groups=32)
VAE = dict(in_channels=3, out_channels=3, latent_channels=4, layers_per_block=2,
           block_out_channels=(128, 256, 512, 512), down_block_types=("DownEncoderBlock2D",) * 4,
           up_block_types=("UpDecoderBlock2D",) * 4, norm_num_groups=32, sample_size=256)
TEXT = dict(vocab_size=49408, hidden_size=1024, intermediate_size=4096, num_attention_heads=16,
            num_hidden_layers=23, max_position_embeddings=77, projection_dim=1024, hidden_act="gelu")


# --smoke: the same code path on the CPU with toy widths, to check the script without a GPU
SMOKE = dict(unet=dict(block_out_channels=(16, 16, 16, 16), attention_head_dim=8, cross_attention_dim=32,
                       norm_num_groups=8),
             vae=dict(block_out_channels=(8, 8, 8, 8), norm_num_groups=4),
             text=dict(hidden_size=32, intermediate_size=64, num_attention_heads=2, num_hidden_layers=2,
                       projection_dim=32, vocab_size=600))


def build_model(device: torch.device, smoke: bool = False):
    from diffusers import AutoencoderKL, DDPMScheduler, UNet3DConditionModel
    from transformers import CLIPTextConfig, CLIPTextModel, CLIPTokenizer

    from pipeline.guidance.mosds import T2VModel
    from tests.pipeline.guidance.tiny_t2v import write_tokenizer_files

    tok_dir = Path("/tmp/s2m_bench_tokenizer")
    vocab = write_tokenizer_files(tok_dir)
    tokenizer = CLIPTokenizer(str(tok_dir / "vocab.json"), str(tok_dir / "merges.txt"), model_max_length=77)
    with torch.device(device):       # initialise the random weights on the GPU (seconds, not minutes)
        unet = UNet3DConditionModel(**{**UNET, **(SMOKE["unet"] if smoke else {})})
        vae = AutoencoderKL(**{**VAE, **(SMOKE["vae"] if smoke else {})})
        text = CLIPTextModel(CLIPTextConfig(**{**TEXT, **(SMOKE["text"] if smoke else {})},
                                            eos_token_id=vocab["<|endoftext|>"],
                                            bos_token_id=vocab["<|startoftext|>"], pad_token_id=vocab["<|endoftext|>"]))
    dtype = torch.float32 if smoke else torch.float16
    for m in (unet, vae, text):
        m.to(dtype).eval().requires_grad_(False)
    vae.enable_gradient_checkpointing()
    sched = DDPMScheduler(beta_start=0.00085, beta_end=0.012, beta_schedule="scaled_linear")
    n_params = sum(p.numel() for p in unet.parameters())
    return T2VModel(unet, vae, text, tokenizer, sched.alphas_cumprod.float(), dtype, device), n_params


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--smoke", action="store_true", help="toy widths on the CPU (checks the script only)")
    args = ap.parse_args()
    if not torch.cuda.is_available() and not args.smoke:
        print("bench/mosds_gpu.py needs a CUDA device; none here, nothing measured.")
        return 0
    from pipeline.config import AnimateOptions
    from pipeline.guidance.mosds import MoSDSGuidance
    from pipeline.motion.init import init_motion
    from pipeline.optimize import optimize_motion
    from tools.synthetic import make_rig

    device = torch.device("cpu" if args.smoke else "cuda")
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    t0 = time.perf_counter()
    model, n_params = build_model(device, args.smoke)
    sync()
    build_s = time.perf_counter() - t0
    options = AnimateOptions(guidance={"backend": "mosds", "render_size": args.size,
                                       "guidance_frames": args.frames},
                             optimize={"iterations": args.iterations, "plateau_patience": 1000})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        guidance = MoSDSGuidance(model, options.guidance)
    rig = make_rig("quadruped", rings=16, segs=20)
    init = init_motion(rig, "a dog running happily", options)
    stamps: list[float] = []

    def progress(fraction, message=""):
        sync()
        stamps.append(time.perf_counter())

    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    start = time.perf_counter()
    res = optimize_motion(rig, init, options, progress=progress, prompt="a dog running happily", guidance=guidance)
    per_iter = [b - a for a, b in zip([start] + stamps[:-2], stamps[:-1])][: res.iterations]
    steady = per_iter[1:] or per_iter
    peak = torch.cuda.max_memory_allocated() / 2**30 if device.type == "cuda" else float("nan")
    name = torch.cuda.get_device_name() if device.type == "cuda" else "CPU (smoke test, toy widths)"
    print(f"device: {name}  torch {torch.__version__}")
    print(f"UNet3D parameters: {n_params / 1e9:.3f} B ({model.dtype}); model build {build_s:.1f} s")
    print("| frames | size | iterations | first iteration s | s / iteration (steady) | peak GPU memory GiB |")
    print("| --- | --- | --- | --- | --- | --- |")
    print(f"| {args.frames} | {args.size} | {res.iterations} | {per_iter[0]:.2f} | "
          f"{statistics.median(steady):.2f} | {peak:.1f} |")
    print(f"mosds losses: {[round(v, 3) for v in res.history.get('mosds', [])]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
