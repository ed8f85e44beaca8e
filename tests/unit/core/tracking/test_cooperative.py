"""Cooperative localization and the network CRLB (swarm.core.tracking.cooperative)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.core.geometry import Layout, enhanced_layout, receiver_positions
from swarm.core.radio import LogDistanceModel, WebotsModel
from swarm.core.tracking.cooperative import localize_cooperatively, network_crlb, network_information

BEACONS = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 3.5]])
LAYOUT = enhanced_layout()
AGENT, HEADING = np.array([1.5, 1.2]), 0.4
EXACT = np.zeros((3, 2, 2))


def distances(layout, position, heading, anchor):
    """Receiver-to-anchor distances from the project's own geometry."""
    world = receiver_positions(np.array([position[0], position[1], 0.0, heading]), layout)[0]
    return np.linalg.norm(world - np.array([anchor[0], anchor[1], 0.0]), axis=1)


def clean_readings(model, anchors, position=AGENT, heading=HEADING, layout=LAYOUT):
    return np.array([model.reading_moments(distances(layout, position, heading, a), 1)[0] for a in anchors])


def packets(m=3, k=100):
    return np.full((m, LAYOUT.size), k)


@pytest.mark.parametrize("model", [WebotsModel(sigma=0.1), LogDistanceModel(sigma_db=4.0)])
@pytest.mark.parametrize("heading", [HEADING, None])
def test_noise_free_readings_give_the_position(model, heading):
    fix = localize_cooperatively(BEACONS, EXACT, clean_readings(model, BEACONS), packets(), LAYOUT, model, heading)
    assert fix.ok and fix.iterations > 0
    np.testing.assert_allclose(fix.position, AGENT, atol=1e-8)


def test_the_covariance_is_the_inverse_information_with_the_anchors_uncertainty_folded_in():
    model = WebotsModel(sigma=0.2)
    sigmas = np.array([np.zeros((2, 2)), np.diag([0.01, 0.04]), np.array([[0.02, 0.01], [0.01, 0.03]])])
    k = packets(k=50)
    fix = localize_cooperatively(BEACONS, sigmas, clean_readings(model, BEACONS), k, LAYOUT, model, HEADING)
    # Independently: finite-difference Jacobians of the mean readings wrt the agent and the anchor,
    # R_a = diag(var) + A Sigma_a A^T, information sum H^T R^-1 H.
    step, information = 1e-6, np.zeros((2, 2))
    for a, anchor in enumerate(BEACONS):
        def mu(p, b):
            return model.reading_moments(distances(LAYOUT, p, HEADING, b), 1)[0]
        h = np.stack([(mu(AGENT + e, anchor) - mu(AGENT - e, anchor)) / (2 * step) for e in np.eye(2) * step], 1)
        g = np.stack([(mu(AGENT, anchor + e) - mu(AGENT, anchor - e)) / (2 * step) for e in np.eye(2) * step], 1)
        variance = model.reading_moments(distances(LAYOUT, AGENT, HEADING, anchor), k[a])[1] ** 2
        r = np.diag(variance) + g @ sigmas[a] @ g.T
        information += h.T @ np.linalg.solve(r, h)
    np.testing.assert_allclose(fix.covariance, np.linalg.inv(information), rtol=1e-5)


def neighbour_trials(model, sigmas, trials, seed, fold=True):
    """NEES of fixes from anchors whose true positions are drawn about their shared estimates."""
    rng = np.random.default_rng(seed)
    k = packets(len(sigmas))
    nees, squared = [], []
    for _ in range(trials):
        truth = np.array([rng.multivariate_normal(b, s) if np.any(s) else b for b, s in zip(BEACONS, sigmas)])
        clean = clean_readings(model, truth)
        z = clean * (1.0 + model.sigma / np.sqrt(k) * rng.standard_normal(clean.shape))
        fix = localize_cooperatively(BEACONS, sigmas if fold else EXACT, z, k, LAYOUT, model, HEADING)
        assert fix.ok
        e = fix.position - AGENT
        nees.append(e @ np.linalg.solve(fix.covariance, e))
        squared.append(e @ e)
    return np.mean(nees), np.sqrt(np.mean(squared))


def test_neighbours_uncertainty_keeps_the_fix_consistent():
    model = WebotsModel(sigma=0.1)
    sigmas = np.array([np.zeros((2, 2)), np.diag([0.05**2, 0.05**2]), np.diag([0.08**2, 0.03**2])])
    folded, _ = neighbour_trials(model, sigmas, 200, seed=4)
    ignored, _ = neighbour_trials(model, sigmas, 50, seed=4, fold=False)
    # NEES of a 2-D estimate is chi2(2): mean 2, standard error 2/sqrt(200) = 0.14 (seeds 4-7 gave
    # 1.98-2.29). Ignoring the neighbours' centimetres of error against millimetres of ranging
    # makes the fix overconfident (57-96).
    assert 1.6 <= folded <= 2.5
    assert ignored > 10.0


def test_the_fix_from_beacons_meets_the_network_bound():
    model = WebotsModel(sigma=0.1)
    nees, rmse = neighbour_trials(model, EXACT, 200, seed=5)
    bound = network_crlb(AGENT[None], BEACONS, [(0, 1, 100), (0, 2, 100), (0, 3, 100)], model, LAYOUT, [HEADING])
    # 200 trials: the RMSE's relative standard error is about 1/sqrt(400) = 5 % (seeds 4-7: 0.92-1.02).
    assert rmse == pytest.approx(bound[0], rel=0.15)
    assert 1.6 <= nees <= 2.5


def test_two_anchors_need_a_prior_and_collinear_ones_too():
    model = WebotsModel(sigma=0.1)
    z = clean_readings(model, BEACONS)
    two = localize_cooperatively(BEACONS[:2], EXACT[:2], z[:2], packets(2), LAYOUT, model, HEADING)
    assert two.reason == "too-few-anchors" and not two.ok
    prior = (AGENT + [0.1, -0.1], np.eye(2) * 0.2**2)
    with_prior = localize_cooperatively(BEACONS[:2], EXACT[:2], z[:2], packets(2), LAYOUT, model, HEADING, *prior)
    assert with_prior.ok
    np.testing.assert_allclose(with_prior.position, AGENT, atol=0.01)  # the prior weighs a little
    line = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]])
    z_line = clean_readings(model, line)
    assert localize_cooperatively(line, EXACT, z_line, packets(), LAYOUT, model, HEADING).reason == "collinear-anchors"
    assert localize_cooperatively(line, EXACT, z_line, packets(), LAYOUT, model, HEADING, *prior).ok


def test_unusable_readings_and_anchors_are_left_out():
    model = WebotsModel(sigma=0.1)
    anchors = np.vstack([BEACONS, [[3.0, 3.0], [0.5, 2.5]]])
    z = clean_readings(model, anchors)
    k = packets(5)
    z[3] = np.nan  # nothing usable from anchor 3
    anchors[4] = np.nan  # anchor 4 does not know where it is
    z[0, 1], k[1, 2] = np.inf, 0  # single readings lost
    fix = localize_cooperatively(anchors, np.zeros((5, 2, 2)), z, k, LAYOUT, model, HEADING)
    assert fix.ok
    np.testing.assert_allclose(fix.position, AGENT, atol=1e-8)
    z[2] = np.nan  # now two anchors are left
    assert localize_cooperatively(anchors, np.zeros((5, 2, 2)), z, k, LAYOUT, model, HEADING).reason == "too-few-anchors"


def test_a_noise_free_model_and_exact_anchors_give_no_weights():
    model = WebotsModel(sigma=0.0)
    fix = localize_cooperatively(BEACONS, EXACT, clean_readings(model, BEACONS), packets(), LAYOUT, model, HEADING)
    assert fix.reason == "singular-readings"


def test_inputs_that_cannot_work_raise():
    model = WebotsModel()
    off_axis = Layout(("F", "L"), [(0.2, 0.0, 0.0), (0.0, 0.2, 0.0)])
    with pytest.raises(ValueError, match="axis"):
        localize_cooperatively(BEACONS, EXACT, np.ones((3, 2)), np.ones((3, 2)), off_axis, model)
    with pytest.raises(ValueError, match="prior"):
        localize_cooperatively(BEACONS, EXACT, np.ones((3, 5)), packets(), LAYOUT, model, HEADING, AGENT)


# --- the network CRLB -----------------------------------------------------------------------------

AGENTS = np.array([[1.0, 1.0], [2.5, 1.5], [2.0, 2.5]])
HEADINGS = np.array([0.3, -1.0, 2.0])


def solo_bound(model, position, heading, layout, heard, packets_):
    """An agent's own known-beacons bound with its heading known: FD Jacobian of its distances."""
    step, information = 1e-6, np.zeros((2, 2))
    for b in heard:
        def d(p):
            return distances(layout, p, heading, b)
        jac = np.stack([(d(position + e) - d(position - e)) / (2 * step) for e in np.eye(2) * step], axis=1)
        information += jac.T @ (model.range_information(d(position), packets_)[:, None] * jac)
    return np.sqrt(np.trace(np.linalg.inv(information)))


@pytest.mark.parametrize("layout", [LAYOUT, None])
def test_without_agent_links_each_agent_has_its_own_bound(layout):
    model = WebotsModel(sigma=0.2)
    links = [(i, 3 + b, 40) for i in range(3) for b in range(3)]
    bound = network_crlb(AGENTS, BEACONS, links, model, layout, HEADINGS if layout else None)
    centre = Layout(("C",), [(0.0, 0.0, 0.0)])
    for i in range(3):
        expected = solo_bound(model, AGENTS[i], HEADINGS[i], layout or centre, BEACONS, 40)
        assert bound[i] == pytest.approx(expected, rel=1e-6)


def test_a_link_between_agents_informs_both():
    model = LogDistanceModel(sigma_db=4.0)
    # Two agents (nodes 0, 1), beacons are nodes 2, 3, 4: agent 0 hears all three, agent 1 two.
    base = [(0, 2, 50), (0, 3, 50), (0, 4, 50), (1, 3, 50), (1, 4, 50)]
    before = network_crlb(AGENTS[:2], BEACONS, base, model)
    after = network_crlb(AGENTS[:2], BEACONS, base + [(1, 0, 50)], model)
    assert np.all(np.isfinite(before)) and np.all(after < before)
    # The information matrix: the link's block enters both agents' diagonals and, negated, the
    # cross terms (the range depends on p_1 - p_0 only).
    link_only = network_information(AGENTS[:2], BEACONS, [(1, 0, 50)], model)
    np.testing.assert_allclose(link_only[:2, :2], link_only[2:, 2:])
    np.testing.assert_allclose(link_only[:2, 2:], -link_only[:2, :2])
    np.testing.assert_allclose(link_only.sum(axis=1), 0.0, atol=1e-12)


def test_agents_that_cannot_be_localized_are_unbounded_and_do_not_spoil_the_others():
    model = WebotsModel(sigma=0.1)
    agents = np.array([[1.0, 1.0], [2.5, 1.5], [2.0, 2.5], [3.0, 0.5]])
    n = len(agents)
    links = [(0, n + b, 100) for b in range(3)]  # agent 0: all beacons
    links += [(1, n, 100), (1, 0, 100)]  # agent 1: one beacon and agent 0: two anchors, bounded
    links += [(2, n + 1, 100)]  # agent 2: a single beacon, a circle of positions
    # agent 3: no links at all
    bound = network_crlb(agents, BEACONS, links, model)
    assert np.isfinite(bound[0]) and np.isfinite(bound[1])
    assert np.isinf(bound[2]) and np.isinf(bound[3])
    alone = network_crlb(agents[:1], BEACONS, [(0, 1 + b, 100) for b in range(3)], model)
    assert bound[0] <= alone[0] * (1 + 1e-9)  # agent 1's link can only help agent 0
    # Two agents ranging only each other: their relative position is known, not where they are.
    assert np.all(np.isinf(network_crlb(agents[:2], BEACONS, [(0, 1, 100), (1, 0, 100)], model)))
    assert np.all(np.isinf(network_crlb(agents[:2], BEACONS, [], model)))


def test_bad_links_and_a_layout_without_headings_raise():
    model = WebotsModel()
    for link in [(0, 0, 10), (2, 0, 10), (0, 6, 10), (-1, 3, 10)]:
        with pytest.raises(ValueError):
            network_crlb(AGENTS[:2], BEACONS, [link], model)
    with pytest.raises(ValueError, match="heading"):
        network_crlb(AGENTS, BEACONS, [(0, 3, 10)], model, LAYOUT)
