from dataclasses import fields, replace

import numpy as np
import pandas as pd
import pytest
import torch

from dipa.data.batch import AgentBatch, collate
from dipa.data.instances import WindowConfig, make_instances
from dipa.data.scenes import make_scene
from dipa.data.track_columns import Anchors, TrackColumns
from dipa.model.config import DiPAConfig
from dipa.model.losses import batch_loss
from dipa.model.network import DiPA, _reduce, futures_in_own_frames, local_history, pair_features, pair_state
from dipa.prediction import agent_frame_to_batch
from tests.conftest import straight_track
from tests.dipa.model.helpers import random_batch, small_model


def test_output_shapes_and_valid_distribution():
    pred = small_model()(random_batch(b=2, a=4))
    assert pred.means.shape == (2, 4, 3, 30, 2) and pred.scales.shape == (2, 4, 3, 30, 2)
    assert pred.rho.shape == (2, 4, 3, 30) and pred.weights.shape == (2, 4, 3)
    torch.testing.assert_close(pred.weights.sum(-1), torch.ones(2, 4))
    assert (pred.scales > 0).all() and (pred.rho.abs() < 1).all()


def test_w_o_blends_w_s_and_w_n_with_k_n():
    pred = small_model()(random_batch())
    torch.testing.assert_close(pred.weights, 0.1 * pred.weights_s + 0.9 * pred.weights_n)
    torch.testing.assert_close(pred.reblend(0.0).weights, pred.weights_s)
    torch.testing.assert_close(pred.reblend(1.0).weights, pred.weights_n)


def test_permuting_agents_permutes_outputs():
    model = small_model()
    batch = random_batch(a=5)
    perm = torch.tensor([3, 0, 4, 1, 2])
    permuted = replace(batch, **{k: getattr(batch, k)[:, perm] for k in
                                 ("history", "history_mask", "attributes", "agent_mask", "future", "future_mask")})
    a, b = model(batch), model(permuted)
    for field in ("means", "scales", "rho", "weights_s", "weights_n"):
        torch.testing.assert_close(getattr(b, field), getattr(a, field)[:, perm], atol=1e-5, rtol=1e-4)


def test_masked_agents_never_influence_others():
    model = small_model()
    batch = random_batch(a=5)            # agent 4 is masked out
    changed = replace(batch, history=batch.history.clone(), attributes=batch.attributes.clone())
    changed.history[:, 4] += 100.0
    changed.attributes[:, 4] = 7.0
    a, b = model(batch), model(changed)
    torch.testing.assert_close(a.means[:, :4], b.means[:, :4])
    torch.testing.assert_close(a.weights[:, :4], b.weights[:, :4])


def test_unmasked_neighbour_does_influence_the_target():
    model = small_model()
    batch = random_batch(a=5)
    changed = replace(batch, history=batch.history.clone())
    changed.history[:, 1, :, :2] += 3.0
    assert not torch.allclose(model(batch).means[:, 0], model(changed).means[:, 0])


@pytest.mark.parametrize("agents", [1, 20, 57], ids=["1-agent", "20-agents", "57-agents"])
def test_any_number_of_agents(agents):
    pred = small_model()(random_batch(b=2, a=agents))
    assert pred.means.shape[1] == agents and torch.isfinite(pred.means).all()


def test_predictions_do_not_depend_on_the_batch_frame():
    # rotate and shift every input: the batch-frame outputs rotate and shift the same way
    model = small_model()
    batch = random_batch(a=4)
    angle = torch.tensor(0.7)
    c, s = torch.cos(angle), torch.sin(angle)
    rot = torch.tensor([[c, -s], [s, c]])
    h = batch.history.clone()
    h[..., 0:2] = h[..., 0:2] @ rot.T + torch.tensor([5.0, -2.0])
    h[..., 2:4] = h[..., 2:4] @ rot.T
    h[..., 4:6] = h[..., 4:6] @ rot.T
    moved = replace(batch, history=h)
    expected = model(batch).means @ rot.T + torch.tensor([5.0, -2.0])
    torch.testing.assert_close(model(moved).means, expected, atol=1e-4, rtol=1e-4)


def test_futures_in_own_frames_are_seen_from_each_agents_last_pose():
    batch = random_batch(b=1, a=2, tf=2)
    batch.history[0, 1, -1, :4] = torch.tensor([2.0, 1.0, 0.0, 1.0])      # at (2, 1), heading +y
    batch.future[0, 1] = torch.tensor([[2.0, 3.0], [1.0, 1.0]])           # 2 m ahead; 1 m to its left
    own = futures_in_own_frames(batch)
    torch.testing.assert_close(own[0, 1], torch.tensor([[2.0, 0.0], [0.0, 1.0]]))


def test_own_frame_mixtures_are_the_batch_frame_mixtures_moved():
    model = small_model()
    batch = random_batch(a=4)
    own, moved = model(batch, own_frames=True), model(batch)
    _, pos, heading = local_history(batch)
    back = agent_frame_to_batch(own.means, own.scales, own.rho, pos, heading)
    for got, want in zip(back, (moved.means, moved.scales, moved.rho)):
        torch.testing.assert_close(got, want)
    torch.testing.assert_close(own.weights, moved.weights)


@pytest.mark.parametrize("pose_i, expected", [
    # i at the origin heading +x; j at (3, 4) m heading +y, moving at (0, -5) m/s
    (((0.0, 0.0), (1.0, 0.0)), (0.3, 0.4, 0.5, 0.0, -0.5, 0.0, 1.0, 20 / 5 / 10)),
    # i at (1, 1) heading +y: j is 3 m ahead and 2 m to its right, coming from its left
    (((1.0, 1.0), (0.0, 1.0)), (0.3, -0.2, 13**0.5 / 10, -0.5, 0.0, 1.0, 0.0, 15 / 13**0.5 / 10)),
], ids=["i-at-origin-heading-x", "i-turned-to-heading-y"])
def test_pair_features_see_the_other_agent_from_i_by_hand(pose_i, expected):
    """dx, dy, distance / 10 m; dvx, dvy / 10 m/s; relative heading (cos, sin); closing
    speed -(d . dv) / |d| / 10 m/s, all in i's frame."""
    (pos_i, heading_i) = pose_i
    state_i = pair_state(torch.tensor(pos_i), torch.zeros(2), torch.tensor(heading_i))
    state_j = pair_state(torch.tensor([3.0, 4.0]), torch.tensor([0.0, -5.0]), torch.tensor([0.0, 1.0]))
    torch.testing.assert_close(pair_features(state_i, state_j), torch.tensor(expected), atol=1e-5, rtol=0)


def test_config_rejects_unknown_variant():
    from dipa.errors import UserInputError

    with pytest.raises(UserInputError, match="variant 'magic'"):
        DiPA(DiPAConfig(variant="magic"))


def test_target_only_decoding_equals_agent_zero_of_the_full_prediction():
    model = small_model()
    batch = random_batch(a=6)
    full, target = model(batch), model(batch, targets_only=True)
    for field in ("means", "scales", "rho", "weights"):
        torch.testing.assert_close(getattr(target, field), getattr(full, field)[:, :1])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_scene_prediction_equals_instance_prediction(seed):
    """forward_scene (each agent and pair encoded once per scene) gives each target what
    forward(targets_only) gives on its own padded instance, up to float rounding."""
    rng = np.random.default_rng(seed)
    frames = range(10)
    tracks = pd.concat([straight_track(f"a{i}", *rng.uniform(-30, 30, 2), *rng.uniform(-8, 8, 2), frames)
                        for i in range(12)], ignore_index=True)
    cfg = WindowConfig(max_neighbours=5, neighbour_radius_m=30.0)
    cols = TrackColumns.from_table(tracks)
    scene = make_scene(cols, cfg, 9, np.ones(12, bool))
    targets = scene.target_instances()
    inst = make_instances(tracks, cfg, anchors=Anchors(targets.scene, targets.track_ids[:, 0], targets.frame),
                          require_future=False)
    model = small_model(seed=seed).eval()
    with torch.no_grad():
        dense = model(collate(inst), targets_only=True)
        sparse = model.forward_scene(scene.tensors())
    for field in ("means", "scales", "rho", "weights", "weights_s", "weights_n"):
        torch.testing.assert_close(getattr(sparse, field), getattr(dense, field), atol=1e-4, rtol=1e-4)


def test_the_max_reductions_train_as_masked_argmax_reductions_would():
    # edges come out of a ReLU: many exact zeros tie for the maximum of a row; forward
    # fills padding as the other agent with a repeat of agent 0, which ties with it
    torch.manual_seed(0)
    pre = torch.randn(3, 5, 5, 4)
    pre[0, 1] = -1.0                                   # a whole row at zero after the ReLU
    mask = torch.ones(3, 5, dtype=torch.bool)
    mask[2, 3:] = False

    def grads(edges_of, reduce):
        x = pre.clone().requires_grad_(True)
        summary, context = reduce(edges_of(x))
        (summary.sum() + 2 * context.sum()).backward()
        return summary.detach(), context.detach(), x.grad

    def repeat_agent_zero(x):
        return torch.relu(torch.where(mask[:, None, :, None], x, x[:, :, :1]))

    def masked(x):
        return torch.relu(x).masked_fill(~mask[:, None, :, None], float("-inf"))

    def by_argmax(edges):
        summary = edges.max(2).values.masked_fill(~mask[..., None], 0.0)
        context = summary.masked_fill(~mask[..., None], float("-inf")).max(1).values
        return summary, torch.where(torch.isfinite(context), context, torch.zeros_like(context))

    ours, reference = grads(repeat_agent_zero, lambda e: _reduce(e, mask)), grads(masked, by_argmax)
    assert ours[2][2, :, 3:].abs().sum() == 0          # padding's own inputs get no gradient
    # a maximum tied by k repeats hands each 1/k of its gradient, summed back: equal to
    # rounding, which may differ by a unit in the last place from the argmax's whole
    for a, b in zip(ours, reference):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7)


def test_training_gradients_of_a_padded_instance_are_those_of_the_instance_alone():
    model = small_model()
    padded = random_batch(a=5)                          # agent 4 is padding
    padded = replace(padded, future_mask=padded.future_mask & padded.agent_mask[..., None])
    alone = AgentBatch(**{f.name: getattr(padded, f.name)[:, :4] if getattr(padded, f.name).dim() > 1
                          and getattr(padded, f.name).shape[1] == 5 else getattr(padded, f.name)
                          for f in fields(AgentBatch)})

    def gradients(batch):
        model.zero_grad()
        batch_loss(model, batch, model.cfg).total.backward()
        return [p.grad.clone() for p in model.parameters()]

    for a, b in zip(gradients(padded), gradients(alone)):     # equal but for float rounding
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("cfg", [DiPAConfig(), DiPAConfig(hidden=16, modes=3), DiPAConfig(history_frames=30,
                                                                                           future_frames=50),
                                 DiPAConfig(lanes=True)],
                         ids=["default", "small", "ngsim-window", "map-aware"])
def test_the_parameter_count_from_layer_sizes_is_the_networks(cfg):
    from dipa.model.network import parameter_count

    assert parameter_count(cfg) == sum(p.numel() for p in DiPA(cfg).parameters())


def test_a_network_too_large_to_build_is_refused_before_it_is_built():
    from dipa.errors import UserInputError
    from dipa.model.build import check_size

    with pytest.raises(UserInputError, match="hidden 2048, 6 modes and 10 \\+ 30 frames has 117 M parameters"):
        check_size(DiPAConfig(hidden=2048))


LANE_FIELDS = ("lane_points", "lane_widths", "lane_mask")


def test_a_map_aware_network_permutes_its_outputs_with_its_agents():
    model = small_model(lanes=True)
    batch = random_batch(a=5)
    perm = torch.tensor([3, 0, 4, 1, 2])
    permuted = replace(batch, **{k: getattr(batch, k)[:, perm] for k in
                                 ("history", "history_mask", "attributes", "agent_mask", "future", "future_mask")
                                 + LANE_FIELDS})
    a, b = model(batch), model(permuted)
    torch.testing.assert_close(b.means, a.means[:, perm], atol=1e-5, rtol=1e-4)


def test_map_aware_predictions_do_not_depend_on_the_batch_frame():
    model = small_model(lanes=True)
    batch = random_batch(a=4)
    angle = torch.tensor(-1.1)
    c, s = torch.cos(angle), torch.sin(angle)
    rot = torch.tensor([[c, -s], [s, c]])
    shift = torch.tensor([-7.0, 3.0])
    h = batch.history.clone()
    h[..., 0:2] = h[..., 0:2] @ rot.T + shift
    h[..., 2:4] = h[..., 2:4] @ rot.T
    h[..., 4:6] = h[..., 4:6] @ rot.T
    moved = replace(batch, history=h, lane_points=batch.lane_points @ rot.T + shift)
    torch.testing.assert_close(model(moved).means, model(batch).means @ rot.T + shift, atol=1e-4, rtol=1e-4)


def test_lanes_move_a_map_aware_prediction_and_masked_pieces_do_not():
    model = small_model(lanes=True)
    batch = random_batch(a=3)
    masked_moved = replace(batch, lane_points=batch.lane_points.clone())
    masked_moved.lane_points[:, :, -1] += 50.0                 # the last piece of every agent is masked
    seen_moved = replace(batch, lane_points=batch.lane_points.clone())
    seen_moved.lane_points[:, 0, 0] += 5.0
    torch.testing.assert_close(model(masked_moved).means, model(batch).means)
    assert not torch.allclose(model(seen_moved).means[:, 0], model(batch).means[:, 0])


def test_an_agent_without_lanes_is_predicted_as_with_every_piece_masked():
    model = small_model(lanes=True)
    batch = random_batch(a=3)
    masked = replace(batch, lane_mask=torch.zeros_like(batch.lane_mask))
    none = replace(batch, **{k: getattr(batch, k)[:, :, :0] for k in LANE_FIELDS})
    torch.testing.assert_close(model(none).means, model(masked).means)


def test_a_map_free_network_reads_no_lanes():
    model = small_model()
    batch = random_batch(a=3)
    moved = replace(batch, lane_points=batch.lane_points + 5.0, lane_mask=torch.ones_like(batch.lane_mask))
    torch.testing.assert_close(model(moved).means, model(batch).means)


def test_map_aware_scene_prediction_equals_instance_prediction():
    """forward_scene reads each agent's lanes in its own frame, forward in the instance's;
    both give a target the same mixture."""
    from dipa.data.lane_context import LanePieces
    from dipa.data.lanes import Lanes

    rng = np.random.default_rng(3)
    frames = range(10)
    tracks = pd.concat([straight_track(f"a{i}", *rng.uniform(-30, 30, 2), *rng.uniform(-8, 8, 2), frames)
                        for i in range(8)], ignore_index=True)
    road = [np.stack([np.linspace(-60, 60, 121), np.full(121, y)], 1) for y in (-10.0, 0.0, 12.0)]
    pieces = LanePieces.of_lanes(Lanes(("a", "b", "c"), tuple(road), np.array([3.5, 3.0, 4.0])))
    cfg = WindowConfig(max_neighbours=5, neighbour_radius_m=30.0)
    cols = TrackColumns.from_table(tracks)
    scene = make_scene(cols, cfg, 9, np.ones(8, bool), pieces)
    targets = scene.target_instances()
    inst = make_instances(tracks, cfg, anchors=Anchors(targets.scene, targets.track_ids[:, 0], targets.frame),
                          require_future=False, maps={str(targets.scene[0]): pieces})
    assert inst.has_lanes.all()
    model = small_model(lanes=True).eval()
    with torch.no_grad():
        dense = model(collate(inst), targets_only=True)
        sparse = model.forward_scene(scene.tensors())
    torch.testing.assert_close(sparse.means, dense.means, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(sparse.weights, dense.weights, atol=1e-4, rtol=1e-4)
