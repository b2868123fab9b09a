"""A trained network (DiPA or MFP-general) as a predictor: eval mode, no gradients, k_n
settable at prediction time, and the optional speed cap the paper uses against unrealistic outputs."""

from __future__ import annotations

import torch
from torch import nn

from dipa.data.batch import AgentBatch
from dipa.data.scenes import SceneBatch
from dipa.data.tracks import FRAME_DT_S
from dipa.prediction import GMMPrediction, PredictionWindow

# On the CPU, a network call takes instances up to this many agent pairs (A * A each).
# Past it, a call's temporaries outgrow the caches, and glibc hands their memory back to
# the system after every call, so that the next call pays page faults for all of it
# again (bench_inference: agents_per_s_batched and eval_targets_per_s against one call).
CPU_PAIRS_PER_CALL = 16384


class DiPAPredictor:
    """`predict(batch) -> GMMPrediction` for a trained network; W_o re-blended with `k_n`.

    The network runs on `device`; inputs and outputs stay on the CPU, where the data and
    the metrics live. Predictions are made in inference mode, which skips autograd's
    version and view bookkeeping on every call, so they cannot enter a graph that trains."""

    def __init__(self, model: nn.Module, k_n: float | None = None, max_speed_mps: float | None = None,
                 device: torch.device | str = "cpu", pairs_per_call: int | None = None):
        """`pairs_per_call`: the most agent pairs per network call (a batch of B instances of
        A agents holds B * A * A); None: CPU_PAIRS_PER_CALL on the CPU, a batch per call on
        a GPU, where larger calls are faster."""
        self.device = torch.device(device)
        self.pairs_per_call = pairs_per_call or (CPU_PAIRS_PER_CALL if self.device.type == "cpu" else None)
        self.model = model.eval().to(self.device)
        self.k = model.cfg.modes
        self.window = PredictionWindow(model.cfg.history_frames, model.cfg.future_frames)
        self.k_n = model.cfg.k_n if k_n is None else k_n
        self.max_speed_mps = max_speed_mps
        # a map-aware network wants lane context in its inputs (online, the network's lanes)
        self.reads_lanes = model.cfg.lanes
        # an ego-conditioned network reads the ego's plan from a batch's `ego` (whatif)
        self.reads_plans = model.cfg.plan

    @torch.inference_mode()
    def predict(self, batch: AgentBatch, targets_only: bool = False) -> GMMPrediction:
        """All agents [B, A, ...], or with `targets_only` agent 0 alone [B, 1, ...]."""
        inputs = self._on_device(batch)
        a = inputs.agent_mask.shape[1]
        step = max(inputs.size, 1) if self.pairs_per_call is None else max(1, self.pairs_per_call // (a * a))
        pred = GMMPrediction.concat([self.model(inputs.instances(start, start + step), targets_only=targets_only)
                                     for start in range(0, max(inputs.size, 1), step)]).reblend(self.k_n)
        pred = self._on_cpu(pred)
        if self.max_speed_mps is not None:
            pred = cap_speed(pred, batch, self.max_speed_mps)
        return pred

    @torch.inference_mode()
    def predict_scene(self, scene: SceneBatch) -> GMMPrediction:
        """Each instance's target [N, 1, ...] in its own frame, as predict(targets_only)
        gives for the same instances."""
        pred = self._on_cpu(self.model.forward_scene(self._on_device(scene)).reblend(self.k_n))
        if self.max_speed_mps is not None:
            pred = cap_speed(pred, scene.target_batch(), self.max_speed_mps)
        return pred

    # no copies, and no per-tensor calls, where the network already runs on the CPU
    def _on_device(self, inputs: AgentBatch | SceneBatch) -> AgentBatch | SceneBatch:
        return inputs if self.device.type == "cpu" else inputs.to(self.device)

    def _on_cpu(self, pred: GMMPrediction) -> GMMPrediction:
        return pred if self.device.type == "cpu" else pred.to("cpu")


def cap_speed(pred: GMMPrediction, batch: AgentBatch, max_speed_mps: float) -> GMMPrediction:
    """Shorten every predicted step longer than max_speed_mps * FRAME_DT_S, keeping its direction;
    later steps move with the shortened path. Means [B, A, K, Tf, 2]; the rest is unchanged."""
    start = batch.history[:, :pred.means.shape[1], -1, :2][:, :, None, None]       # [B, A, 1, 1, 2]
    path = torch.cat([start.expand(*pred.means.shape[:3], 1, 2), pred.means], -2)
    steps = path.diff(dim=-2)
    length = torch.linalg.vector_norm(steps, dim=-1, keepdim=True)
    limit = max_speed_mps * FRAME_DT_S
    steps = steps * torch.clamp(limit / length.clamp_min(1e-9), max=1.0)
    means = start + steps.cumsum(-2)
    return GMMPrediction(means, pred.scales, pred.rho, pred.weights, pred.weights_s, pred.weights_n)
