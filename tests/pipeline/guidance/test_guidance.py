"""Guidance backends: registry, model-directory checks, the MoSDS arithmetic, and MoSDS on a tiny
random text-to-video model loaded through the real loader."""

import shutil
import warnings

import pytest
import torch

from pipeline.config import GuidanceOptions
from pipeline.errors import InputError, UnknownBackendError
from pipeline.guidance import sds
from pipeline.guidance.null import NoGuidance
from pipeline.guidance.registry import BACKENDS, make_guidance

SMALL = GuidanceOptions(render_size=32, guidance_frames=4)


def load_tiny(path, options=SMALL):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return make_guidance("mosds", options, model_dir=path, device="cpu")


def test_registry_is_a_plain_dict_and_none_is_free():
    assert set(BACKENDS) == {"none", "mosds"}
    g = make_guidance("none")
    assert isinstance(g, NoGuidance) and not g.needs_frames
    out = g(None, "a dog", torch.Generator().manual_seed(0))
    assert float(out.loss) == 0.0
    with pytest.raises(UnknownBackendError) as exc:
        make_guidance("stable-dreamfusion")
    assert exc.value.valid == ["mosds", "none"]


def test_missing_model_directory(tmp_path, monkeypatch):
    monkeypatch.delenv("S2M_T2V_MODEL_DIR", raising=False)
    with pytest.raises(InputError) as exc:
        make_guidance("mosds", SMALL)
    assert exc.value.code == "guidance_unavailable" and "S2M_T2V_MODEL_DIR" in exc.value.message
    with pytest.raises(InputError) as exc:
        make_guidance("mosds", SMALL, model_dir=tmp_path / "nowhere")
    assert exc.value.code == "guidance_unavailable" and "nowhere" in exc.value.message


def test_incomplete_model_directory_lists_what_is_missing(tiny_t2v_dir, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(tiny_t2v_dir, broken)
    (broken / "unet" / "diffusion_pytorch_model.safetensors").unlink()
    shutil.rmtree(broken / "scheduler")
    with pytest.raises(InputError) as exc:
        make_guidance("mosds", SMALL, model_dir=broken)
    msg = exc.value.message
    assert exc.value.code == "guidance_unavailable" and str(broken) in msg
    assert "unet/diffusion_pytorch_model.safetensors" in msg and "scheduler/scheduler_config.json" in msg
    assert "vae" not in msg


def test_split_residual_parts():
    torch.manual_seed(0)
    delta = torch.randn(1, 4, 6, 5, 5)
    appear, motion = sds.split_residual(delta)
    assert torch.allclose(motion.mean(dim=2), torch.zeros(1, 4, 5, 5), atol=1e-6)     # zero temporal mean
    assert torch.allclose(appear, appear[:, :, :1].expand_as(appear))                   # constant over frames
    assert torch.allclose(appear + motion, delta, atol=1e-6)
    assert torch.allclose(appear[:, :, 0], delta.mean(2), atol=1e-6)


def test_mosds_gradient_weights_and_lambda_appear_zero():
    torch.manual_seed(1)
    eps, noise = torch.randn(1, 4, 5, 3, 3), torch.randn(1, 4, 5, 3, 3)
    appear, motion = sds.split_residual(eps - noise)
    g = sds.mosds_gradient(eps, noise, 0.5, 0.1, 2.0)
    assert torch.allclose(g, 0.5 * (0.1 * appear + 2.0 * motion), atol=1e-6)
    g0 = sds.mosds_gradient(eps, noise, 0.5, 0.0, 1.0)
    assert torch.allclose(g0.mean(2), torch.zeros(1, 4, 3, 3), atol=1e-6)               # appearance removed
    assert torch.allclose(g0, 0.5 * motion, atol=1e-6)
    bad = eps.clone()
    bad[0, 0, 0, 0, 0] = float("nan")
    assert torch.isfinite(sds.mosds_gradient(bad, noise, 1.0, 1.0, 1.0)).all()


def test_proxy_loss_gradient_is_the_injected_gradient():
    z = torch.randn(1, 4, 3, 2, 2, requires_grad=True)
    grad = torch.randn(1, 4, 3, 2, 2)
    sds.proxy_loss(z, grad).backward()
    assert torch.allclose(z.grad, grad)


def test_timestep_range_and_noise():
    gen = torch.Generator().manual_seed(0)
    taus = [sds.sample_timestep(1000, 0.02, 0.5, gen) for _ in range(200)]
    assert min(taus) >= 20 and max(taus) <= 500 and len(set(taus)) > 50
    z, n = torch.ones(3), torch.zeros(3)
    assert torch.allclose(sds.add_noise(z, n, 0.25), torch.full((3,), 0.5))
    assert sds.sds_weight(0.25) == 0.75


def test_tiny_model_loads_from_settings_and_scores(tiny_t2v_dir, monkeypatch):
    monkeypatch.setenv("S2M_T2V_MODEL_DIR", str(tiny_t2v_dir))
    with pytest.warns(RuntimeWarning, match="very slow"):
        g = make_guidance("mosds", SMALL, device="cpu")
    assert g.needs_frames and g.num_frames == 4 and g.render_size == 32
    assert not any(p.requires_grad for p in g.model.unet.parameters())                 # frozen
    frames = torch.rand(4, 3, 40, 40, requires_grad=True)
    out = g(frames, "a dog running", torch.Generator().manual_seed(3))
    out.loss.backward()
    assert torch.isfinite(frames.grad).all() and frames.grad.abs().sum() > 0
    assert 20 <= out.stats["timestep"] <= 500
    again = g(frames.detach(), "a dog running", torch.Generator().manual_seed(3))
    assert float(again.loss) == pytest.approx(float(out.loss.detach()), rel=1e-5)              # seeded


def test_mosds_latent_gradient_matches_split(tiny_t2v_dir):
    """The gradient reaching the latents is w(τ)(λa·mean + λm·deviation) of the real UNet residual."""
    opts = GuidanceOptions(render_size=32, guidance_frames=4, lambda_appear=0.0, lambda_motion=1.0)
    g = load_tiny(tiny_t2v_dir, opts)
    frames = torch.rand(4, 3, 32, 32)
    z = g.encode(frames).detach().requires_grad_(True)
    gen = torch.Generator().manual_seed(0)
    tau = sds.sample_timestep(g.model.num_train_timesteps, opts.t_min, opts.t_max, gen)
    noise = torch.randn(z.shape, generator=gen)
    ab = float(g.model.alphas_cumprod[tau])
    eps = g.predict_noise(sds.add_noise(z.detach(), noise, ab), tau, g.text_embeddings("a cat"))
    grad = sds.mosds_gradient(eps, noise, sds.sds_weight(ab), 0.0, 1.0)
    sds.proxy_loss(z, grad).backward()
    assert torch.allclose(z.grad.mean(dim=2), torch.zeros_like(z.grad[:, :, 0]), atol=1e-5)
    assert z.grad.abs().max() > 0
