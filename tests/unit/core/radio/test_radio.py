"""Signal models and one tick of reception with cross-talk (swarm.core.radio)."""

from __future__ import annotations

import collections
import dataclasses
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers.scenes import coord, headings
from swarm.core import radio
from swarm.core.geometry import basic_layout, enhanced_layout, receiver_positions
from swarm.core.radio import Channels, LogDistanceModel, Receivers, Transmissions, WebotsModel, receive
from swarm.core.rng import Stream, name_word

RSSI, LOSS = Stream(5, "rssi"), Stream(5, "loss")

# --- builders --------------------------------------------------------------------------------


def transmissions(rows) -> Transmissions:
    """rows: (position, channel, slot, power, sender index, sender name)."""
    rows = list(rows)
    if not rows:
        return Transmissions(np.zeros((0, 3)), *(np.zeros(0, dtype=int),) * 2, np.zeros(0), np.zeros(0, dtype=int), np.zeros(0, dtype=np.uint64))
    pos, ch, slot, power, sender, name = zip(*rows)
    return Transmissions(
        position=np.array(pos, dtype=float).reshape(-1, 3),
        channel=np.array(ch, dtype=np.int64),
        slot=np.array(slot, dtype=np.int64),
        power=np.array(power, dtype=float),
        sender=np.array(sender, dtype=np.int64),
        sender_word=np.array([name_word(n) for n in name], dtype=np.uint64),
    )


def receivers(robots) -> Receivers:
    """robots: (pose (x, y, z, heading), layout, channel, name)."""
    positions, owner, index, centre, channel, keys = [], [], [], [], [], []
    for i, (pose, layout, ch, name) in enumerate(robots):
        positions.append(receiver_positions(np.asarray(pose, float), layout)[0])
        owner.append(np.full(layout.size, i))
        index.append(np.arange(layout.size))
        centre.append(pose[:3])
        channel.append(ch)
        keys.append(name_word(name))
    return Receivers(
        position=np.concatenate(positions),
        owner=np.concatenate(owner),
        index=np.concatenate(index),
        centre=np.array(centre, dtype=float),
        channel=np.array(channel, dtype=np.int64),
        robot_word=np.array(keys, dtype=np.uint64),
    )


def by_pair(deliveries, tx_ids=None, rx_ids=None) -> dict:
    """{(robot id, packet id): readings} from a Deliveries, ids mapped through the given lists."""
    out = {}
    for p, (robot, packet) in enumerate(zip(deliveries.robot, deliveries.packet)):
        key = (robot if rx_ids is None else rx_ids[robot], packet if tx_ids is None else tx_ids[packet])
        out[key] = deliveries.readings[deliveries.offset[p] : deliveries.offset[p + 1]].copy()
    return out


def one_link(sigma=0.1, n_slots=1, distance=2.0, layout=None, model=None, channels=Channels(), tick=0):
    """One emitter at the origin sending in slots 0..n-1; one robot ``distance`` m away on +x."""
    layout = enhanced_layout() if layout is None else layout
    model = WebotsModel(sigma=sigma) if model is None else model
    tx = transmissions(((0, 0, 0), 1, s, 1.0, -1, "beacon") for s in range(n_slots))
    rx = receivers([((distance, 0, 0, 0.3), layout, 1, "robot")])
    return receive(model, channels, tx, rx, tick, RSSI, LOSS), rx


def mean_power_at(rx, position, model, power=1.0):
    return power * model.mean_power(np.linalg.norm(rx.position - np.asarray(position, float), axis=1))


# --- models ----------------------------------------------------------------------------------


@given(st.floats(0.01, 100), st.floats(0.1, 10))
def test_webots_mean_power_and_its_inverse(d, power):
    model = WebotsModel(power=power, sigma=0.1)
    s = model.mean_power(np.array([d]))
    assert s[0] == pytest.approx(power / d**2, rel=1e-14)
    assert model.range_from_reading(s)[0] == pytest.approx(d, rel=1e-14)


@given(st.floats(0.01, 100), st.floats(-80, 0), st.floats(0.1, 5), st.floats(1.5, 4))
def test_log_distance_mean_follows_p0_minus_10_n_log10_d_over_d0(d, p0, d0, n):
    model = LogDistanceModel(p0_dbm=p0, d0_m=d0, exponent=n, sigma_db=4.0)
    dbm = 10 * np.log10(model.mean_power(np.array([d])))[0]
    assert dbm == pytest.approx(p0 - 10 * n * np.log10(d / d0), abs=1e-9)
    assert model.range_from_reading(np.array([dbm]))[0] == pytest.approx(d, rel=1e-9)
    assert model.measure(model.mean_power(np.array([d])), np.zeros(1))[0] == pytest.approx(dbm, abs=1e-9)


def test_valid_readings():
    webots, log = WebotsModel(), LogDistanceModel()
    values = np.array([1.0, 0.0, -1.0, np.nan, np.inf])
    np.testing.assert_array_equal(webots.valid_reading(values), [True, False, False, False, False])
    np.testing.assert_array_equal(log.valid_reading(values), [True, True, True, False, False])


def test_range_information_matches_the_gaussian_fisher_formula():
    d, k = np.array([2.0]), 100
    assert WebotsModel(sigma=0.1).range_information(d, k)[0] == pytest.approx((2 / 2.0) ** 2 * (k / 0.01 + 2))
    slope = 10 * 2.5 / (2.0 * np.log(10))
    assert LogDistanceModel(exponent=2.5, sigma_db=4.0).range_information(d, k)[0] == pytest.approx(slope**2 * k / 16)


@pytest.mark.parametrize("sigma", [0.05, 0.1, 0.3])
def test_webots_noise_std_is_sigma_times_s(sigma):
    n = 20_000
    deliveries, rx = one_link(sigma=sigma, n_slots=n)
    readings = deliveries.readings.reshape(n, 5)
    s = mean_power_at(rx, (0, 0, 0), WebotsModel())
    # Standard errors: of the mean sigma S / sqrt(n), of the std about sigma S / sqrt(2 n).
    np.testing.assert_array_less(np.abs(readings.mean(axis=0) - s), 5 * sigma * s / np.sqrt(n))
    np.testing.assert_array_less(np.abs(readings.std(axis=0, ddof=1) - sigma * s), 5 * sigma * s / np.sqrt(2 * n))
    # Receivers of one robot get independent noise.
    z = (readings - s) / (sigma * s)
    assert abs(np.corrcoef(z[:, 0], z[:, 1])[0, 1]) < 5 / np.sqrt(n)


def test_log_distance_readings_have_the_formula_mean_and_sigma_db_spread():
    n, model = 20_000, LogDistanceModel(p0_dbm=-42.0, d0_m=1.0, exponent=2.2, sigma_db=3.0)
    deliveries, rx = one_link(n_slots=n, model=model, distance=3.0)
    readings = deliveries.readings.reshape(n, 5)
    d = np.linalg.norm(rx.position, axis=1)
    expected = -42.0 - 10 * 2.2 * np.log10(d / 1.0)
    np.testing.assert_array_less(np.abs(readings.mean(axis=0) - expected), 5 * 3.0 / np.sqrt(n))
    np.testing.assert_array_less(np.abs(readings.std(axis=0, ddof=1) - 3.0), 5 * 3.0 / np.sqrt(2 * n))


def test_zero_noise_reads_the_mean_power_exactly():
    deliveries, rx = one_link(sigma=0.0)
    np.testing.assert_allclose(deliveries.readings, mean_power_at(rx, (0, 0, 0), WebotsModel()), rtol=1e-15)


# --- who receives what -----------------------------------------------------------------------


def test_delivery_layout_sorted_by_robot_then_packet_with_offsets():
    tx = transmissions([((0, 0, 0), 1, 0, 1.0, -1, "a"), ((5, 0, 0), 2, 1, 1.0, -1, "b"), ((0, 5, 0), 1, 2, 1.0, -1, "c")])
    rx = receivers([((1, 1, 0, 0), basic_layout(), 1, "r0"), ((2, 2, 0, 0), enhanced_layout(), 2, "r1"), ((3, 1, 0, 0), enhanced_layout(), 1, "r2")])
    d = receive(WebotsModel(), Channels(), tx, rx, 0, RSSI, LOSS)
    assert d.robot.tolist() == [0, 0, 1, 2, 2] and d.packet.tolist() == [0, 2, 1, 0, 2]
    assert d.offset.tolist() == [0, 4, 8, 13, 18, 23] and len(d.readings) == 23


def test_radio_off_other_channel_and_own_packets_are_not_received():
    tx = transmissions([((0, 0, 0), 1, 0, 1.0, 0, "r0"), ((3, 0, 0), 1, 1, 1.0, -1, "e")])
    rx = receivers([((0, 0, 0, 0), enhanced_layout(), 1, "r0"), ((1, 1, 0, 0), enhanced_layout(), -1, "off"), ((2, 1, 0, 0), enhanced_layout(), 2, "other")])
    d = receive(WebotsModel(), Channels(), tx, rx, 0, RSSI, LOSS)
    assert list(zip(d.robot.tolist(), d.packet.tolist())) == [(0, 1)]


def test_empty_tick():
    rx = receivers([((0, 0, 0, 0), enhanced_layout(), 1, "r0")])
    d = receive(WebotsModel(), Channels(), transmissions([]), rx, 0, RSSI, LOSS)
    assert len(d.robot) == 0 and d.offset.tolist() == [0]


def test_max_range_is_measured_to_the_robot_centre():
    rules = Channels(max_range_m=5.0)
    near, _ = one_link(distance=4.999, channels=rules)
    far, _ = one_link(distance=5.001, channels=rules)
    assert len(near.robot) == 1 and len(far.robot) == 0


# --- cross-talk ------------------------------------------------------------------------------

NOISELESS = WebotsModel(sigma=0.0)
ROBOT = ((2.0, 1.0, 0.0, 0.4), enhanced_layout(), 1, "robot")
BEACON = ((0.0, 0.0, 0.0), 1, 3, 1.0, -1, "beacon")


def beacon_reading(others, rules=Channels(), model=NOISELESS):
    tx = transmissions([BEACON, *others])
    rx = receivers([ROBOT])
    return by_pair(receive(model, rules, tx, rx, 0, RSSI, LOSS)), rx


def test_overlapping_co_channel_transmission_adds_its_power():
    other = ((4.0, 3.0, 0.0), 1, 3, 2.0, -1, "talker")
    readings, rx = beacon_reading([other])
    expected = mean_power_at(rx, BEACON[0], NOISELESS) + mean_power_at(rx, other[0], NOISELESS, power=2.0)
    np.testing.assert_allclose(readings[(0, 0)], expected, rtol=1e-14)
    np.testing.assert_allclose(readings[(0, 1)], expected, rtol=1e-14)  # both packets read the slot total


def test_non_overlapping_transmission_adds_nothing():
    alone, rx = beacon_reading([])
    readings, _ = beacon_reading([((4.0, 3.0, 0.0), 1, 4, 2.0, -1, "talker")])  # next slot
    np.testing.assert_array_equal(readings[(0, 0)], alone[(0, 0)])
    np.testing.assert_allclose(alone[(0, 0)], mean_power_at(rx, BEACON[0], NOISELESS), rtol=1e-15)


@pytest.mark.parametrize("leak", [0.0, 0.05, 0.5])
def test_adjacent_channel_leaks_a_fraction_and_two_channels_away_nothing(leak):
    rules = Channels(adjacent_leak=leak)
    adjacent = ((4.0, 3.0, 0.0), 2, 3, 1.0, -1, "talker")
    readings, rx = beacon_reading([adjacent], rules)
    expected = mean_power_at(rx, BEACON[0], NOISELESS) + leak * mean_power_at(rx, adjacent[0], NOISELESS)
    np.testing.assert_allclose(readings[(0, 0)], expected, rtol=1e-14)
    assert (0, 1) not in readings  # the robot is not tuned to channel 2
    far_channel, _ = beacon_reading([((4.0, 3.0, 0.0), 3, 3, 1.0, -1, "talker")], rules)
    np.testing.assert_allclose(far_channel[(0, 0)], mean_power_at(rx, BEACON[0], NOISELESS), rtol=1e-15)


def test_a_robot_s_own_transmission_does_not_add_to_its_readings():
    tx = transmissions([BEACON, ((2.0, 1.0, 0.0), 1, 3, 1.0, 0, "robot")])
    rx = receivers([ROBOT])
    readings = by_pair(receive(NOISELESS, Channels(), tx, rx, 0, RSSI, LOSS))
    assert list(readings) == [(0, 0)]
    np.testing.assert_allclose(readings[(0, 0)], mean_power_at(rx, BEACON[0], NOISELESS), rtol=1e-15)


def test_sir_threshold_drops_drowned_packets_only():
    rules = Channels(sir_threshold_db=3.0)
    # An interferer of equal power at the beacon's mirror image: SIR ~ 0 dB for both packets.
    equal = ((4.0, 2.0, 0.0), 1, 3, 1.0, -1, "talker")
    readings, _ = beacon_reading([equal], rules)
    assert readings == {}
    # A weak interferer (power 0.01, farther): the beacon's SIR is ~ 25 dB, the interferer's ~ -25 dB.
    weak = ((6.0, 3.0, 0.0), 1, 3, 0.01, -1, "talker")
    readings, rx = beacon_reading([weak], rules)
    assert list(readings) == [(0, 0)]
    expected = mean_power_at(rx, BEACON[0], NOISELESS) + mean_power_at(rx, weak[0], NOISELESS, 0.01)
    np.testing.assert_allclose(readings[(0, 0)], expected, rtol=1e-14)
    # Without interference the SIR is infinite: kept.
    alone, _ = beacon_reading([], rules)
    assert list(alone) == [(0, 0)]


def test_sir_threshold_boundary():
    # Two equidistant equal emitters: SIR is exactly 0 dB for each.
    robot = ((0.0, 0.0, 0.0, 0.0), basic_layout(0.0001), 1, "robot")
    tx = transmissions([((3, 0, 0), 1, 0, 1.0, -1, "a"), ((-3, 0, 0), 1, 0, 1.0, -1, "b")])
    rx = receivers([robot])
    kept = receive(NOISELESS, Channels(sir_threshold_db=-0.1), tx, rx, 0, RSSI, LOSS)
    lost = receive(NOISELESS, Channels(sir_threshold_db=+0.1), tx, rx, 0, RSSI, LOSS)
    assert len(kept.robot) == 2 and len(lost.robot) == 0


@pytest.mark.parametrize("p", [0.1, 0.5])
def test_loss_probability_is_roughly_right_and_loses_whole_packets(p):
    n = 20_000
    deliveries, _ = one_link(n_slots=n, channels=Channels(loss_probability=p))
    received = len(deliveries.robot)
    assert abs(received / n - (1 - p)) < 5 * np.sqrt(p * (1 - p) / n)
    assert len(deliveries.readings) == 5 * received  # a lost packet is lost at every receiver


def test_loss_is_independent_per_robot():
    n, p = 20_000, 0.5
    tx = transmissions(((0, 0, 0), 1, s, 1.0, -1, "beacon") for s in range(n))
    rx = receivers([((2, 0, 0, 0), enhanced_layout(), 1, "r0"), ((0, 2, 0, 0), enhanced_layout(), 1, "r1")])
    d = receive(WebotsModel(), Channels(loss_probability=p), tx, rx, 0, RSSI, LOSS)
    got = np.zeros((2, n), dtype=bool)
    got[d.robot, d.packet] = True
    both = np.mean(got[0] & got[1])
    assert abs(both - (1 - p) ** 2) < 5 * np.sqrt(0.25 * 0.75 / n)


# --- determinism: order of rows and unrelated robots change nothing --------------------------


@st.composite
def busy_ticks(draw):
    n_tx = draw(st.integers(1, 9))
    rows = []
    for i in range(n_tx):
        pos = (draw(coord(-6, 6)), draw(coord(-6, 6)), draw(st.sampled_from([0.0, 0.5])))
        rows.append((pos, draw(st.integers(1, 3)), draw(st.integers(0, 2)), draw(st.sampled_from([1.0, 0.3, 2.0])), -1, f"t{i}"))
    robots = []
    for j in range(draw(st.integers(1, 3))):
        pose = (draw(coord(-6, 6)), draw(coord(-6, 6)), 0.0, draw(headings))
        robots.append((pose, enhanced_layout(), draw(st.integers(1, 3)), f"r{j}"))
    rules = Channels(
        adjacent_leak=draw(st.sampled_from([0.0, 0.2])),
        loss_probability=draw(st.sampled_from([0.0, 0.3])),
        sir_threshold_db=draw(st.sampled_from([None, -3.0])),
    )
    return rows, robots, rules, draw(st.permutations(range(n_tx))), draw(st.integers(0, 10**6))


@settings(max_examples=200)
@given(busy_ticks(), st.sampled_from(["webots", "log"]))
def test_reordering_the_transmissions_changes_no_reading(tick_data, kind):
    rows, robots, rules, perm, tick = tick_data
    model = WebotsModel(sigma=0.2) if kind == "webots" else LogDistanceModel()
    rx = receivers(robots)
    first = by_pair(receive(model, rules, transmissions(rows), rx, tick, RSSI, LOSS))
    again = by_pair(receive(model, rules, transmissions([rows[i] for i in perm]), rx, tick, RSSI, LOSS), tx_ids=list(perm))
    assert first.keys() == again.keys()
    for key in first:
        assert np.array_equal(first[key], again[key]), key


@settings(max_examples=100)
@given(busy_ticks(), st.sampled_from([7, 2**30, -5]))
def test_an_unrelated_transmitter_or_robot_changes_no_reading(tick_data, stranger_slot):
    # A stranger in slot 2**30 or -5 puts the slots on air out of a presence table's reach:
    # they are then ranked by a sort, and nothing may change either way.
    rows, robots, rules, _, tick = tick_data
    model = WebotsModel(sigma=0.2)
    rules = Channels(adjacent_leak=rules.adjacent_leak, loss_probability=rules.loss_probability)
    base = by_pair(receive(model, rules, transmissions(rows), receivers(robots), tick, RSSI, LOSS))
    # A transmitter on channel 9 (no robot listens within one channel of it) in a slot of its own.
    extra_tx = rows + [((1.0, 1.0, 0.0), 9, stranger_slot, 5.0, -1, "stranger")]
    # And a robot listening on channel 9, inserted first so every other robot's index shifts.
    extra_rx = [((0.5, -0.5, 0.0, 0.0), enhanced_layout(), 9, "listener")] + robots
    more = by_pair(receive(model, rules, transmissions(extra_tx), receivers(extra_rx), tick, RSSI, LOSS), rx_ids=[None] + list(range(len(robots))))
    more = {k: v for k, v in more.items() if k[0] is not None}
    assert base.keys() == more.keys()
    for key in base:
        assert np.array_equal(base[key], more[key]), key


def deliveries_equal(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip((a.robot, a.packet, a.readings, a.offset), (b.robot, b.packet, b.readings, b.offset)))


@settings(max_examples=200)
@given(busy_ticks(), st.sampled_from(["webots", "log"]), st.booleans())
def test_skipping_the_slot_sums_of_isolated_packets_changes_no_bit(tick_data, kind, robots_send):
    # Without leak and with one packet per slot and channel, receive skips the slot sums: it
    # takes every other term of a reading's slot total to be an exact 0.0 (packets of other
    # channels in the same slot, the robot's own packets, lost and out-of-range ones). Forcing
    # the sums must change no bit. Slots are numbered per channel, so channels share slots.
    rows, robots, rules, _, tick = tick_data
    per_channel = collections.Counter()
    isolated = []
    for i, (pos, ch, _, power, sender, name) in enumerate(rows):
        if robots_send:  # from their centres: their own packets are in their slot sums
            j = i % len(robots)
            pos, sender, name = robots[j][0][:3], j, robots[j][3]
        isolated.append((pos, ch, per_channel[ch], power, sender, name))
        per_channel[ch] += 1
    model = WebotsModel(sigma=0.2) if kind == "webots" else LogDistanceModel()
    rules = dataclasses.replace(rules, adjacent_leak=0.0, max_range_m=4.0 if tick % 2 else np.inf)
    tx, rx = transmissions(isolated), receivers(robots)
    assert radio.planning._no_shared_slot(tx.slot, tx.channel)
    skipped = receive(model, rules, tx, rx, tick, RSSI, LOSS)
    with mock.patch.object(radio.planning, "_no_shared_slot", return_value=False):
        summed = receive(model, rules, tx, rx, tick, RSSI, LOSS)
    assert deliveries_equal(skipped, summed)


@settings(max_examples=100)
@given(busy_ticks())
def test_link_states_hashed_once_give_the_same_noise(tick_data):
    rows, robots, rules, _, tick = tick_data
    # The robots transmit (the link states cover robot senders only), each at its own centre.
    rows = [(robots[i % len(robots)][0][:3], ch, slot, power, i % len(robots), robots[i % len(robots)][3])
            for i, (_, ch, slot, power, _, _) in enumerate(rows)]
    rx = receivers(robots)
    linked = dataclasses.replace(rx, link_state=RSSI.state(rx.robot_word[:, None], rx.robot_word[None, :]))
    tx = transmissions(rows)
    assert deliveries_equal(receive(WebotsModel(), rules, tx, rx, tick, RSSI, LOSS), receive(WebotsModel(), rules, tx, linked, tick, RSSI, LOSS))



@settings(max_examples=200)
@given(busy_ticks(), busy_ticks(), st.sampled_from(["webots", "log"]), st.booleans())
def test_a_reusable_plan_read_at_another_tick_and_other_poses_gives_that_ticks_readings(tick_data, later, kind, robots_send):
    # The plan (who gets which packet, the readings' noise keys) is made once; the same
    # listeners and packets read at a later tick, moved and at other powers, must give exactly
    # what a fresh receive gives then. ``later`` only lends new positions, powers and a tick.
    rows, robots, rules, _, tick = tick_data
    if robots_send:  # robot senders take the link-state path of the noise keys
        rows = [(robots[i % len(robots)][0][:3], ch, slot, power, i % len(robots), robots[i % len(robots)][3])
                for i, (_, ch, slot, power, _, _) in enumerate(rows)]
    rules = dataclasses.replace(rules, loss_probability=0.0)
    model = WebotsModel(sigma=0.2) if kind == "webots" else LogDistanceModel()
    rx = receivers(robots)
    if robots_send:
        rx = dataclasses.replace(rx, link_state=RSSI.state(rx.robot_word[:, None], rx.robot_word[None, :]))
    plan = radio.plan_deliveries(rules, transmissions(rows), rx, tick, RSSI, LOSS)
    assert plan.reusable

    new_rows, new_robots, _, _, new_tick = later
    moved = [(new_rows[i % len(new_rows)][0], ch, slot, new_rows[i % len(new_rows)][3], sender, name)
             for i, (_, ch, slot, _, sender, name) in enumerate(rows)]
    moved_robots = [(new_robots[j % len(new_robots)][0], layout, ch, name) for j, (_, layout, ch, name) in enumerate(robots)]
    tx_later = transmissions(moved)
    rx_later = dataclasses.replace(receivers(moved_robots), link_state=rx.link_state)
    fresh = receive(model, rules, tx_later, rx_later, new_tick, RSSI, LOSS)
    assert deliveries_equal(radio.read_deliveries(model, rules, plan, tx_later, rx_later, new_tick), fresh)


@settings(max_examples=200)
@given(busy_ticks(), st.sampled_from(["webots", "log"]), st.integers(1, 12))
def test_powers_read_with_a_block_of_ticks_noise_give_each_ticks_own_readings_bit_for_bit(tick_data, kind, ticks):
    # World reads a still swarm's powers once, with the noise of every tick it drew ahead:
    # row k must be what reading the plan at tick + k alone gives, SIR losses included.
    rows, robots, rules, _, tick = tick_data
    rules = dataclasses.replace(rules, loss_probability=0.0)
    model = WebotsModel(sigma=0.2) if kind == "webots" else LogDistanceModel()
    tx, rx = transmissions(rows), receivers(robots)
    plan = radio.plan_deliveries(rules, tx, rx, tick, RSSI, LOSS)
    block = radio.read_powers(model, radio.received_powers(model, rules, plan, tx, rx), plan.noise(tick, ticks))
    assert block.readings.shape == (ticks, block.offset[-1])
    for k in range(ticks):
        alone = radio.read_deliveries(model, rules, plan, tx, rx, tick + k)
        assert [a.tobytes() for a in (block.robot, block.packet, block.offset, block.readings[k])] == [
            a.tobytes() for a in (alone.robot, alone.packet, alone.offset, alone.readings)]


def plans_equal(a, b) -> bool:
    """Every field of two DeliveryPlans the same, arrays bit for bit and of the same dtype."""
    for field in dataclasses.fields(radio.DeliveryPlan):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not (isinstance(x, np.ndarray) and isinstance(y, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape
                    and x.tobytes() == y.tobytes()):
                return False
        elif x != y:
            return False
    return True


@settings(max_examples=200)
@given(busy_ticks(), st.lists(st.lists(st.sampled_from([-1, 1, 2, 3]), min_size=3, max_size=3), min_size=1, max_size=6),
       st.booleans())
def test_a_planner_gives_the_fresh_plan_bit_for_bit_as_robots_tune_in_and_out(tick_data, tunings, robots_send):
    # A planner keeps each robot's share of a plan per channel and makes a plan of the shares:
    # whatever the robots tune to, in whatever order, its plan must be plan_deliveries' own
    # (with loss, it is: the planner makes such plans afresh).
    rows, robots, rules, _, tick = tick_data
    rx = receivers(robots)
    if robots_send:  # robot senders, with the link states World hands over
        rows = [(robots[i % len(robots)][0][:3], ch, slot, power, i % len(robots), robots[i % len(robots)][3])
                for i, (_, ch, slot, power, _, _) in enumerate(rows)]
        rx = dataclasses.replace(rx, link_state=RSSI.state(rx.robot_word[:, None], rx.robot_word[None, :]))
    tx = transmissions(rows)
    planner = radio.DeliveryPlanner(rules, RSSI, LOSS)
    for tuning in tunings:
        tuned = dataclasses.replace(rx, channel=np.array(tuning[:len(robots)], dtype=np.int64))
        assert plans_equal(planner.plan(tx, tuned, tick), radio.plan_deliveries(rules, tx, tuned, tick, RSSI, LOSS))


def test_a_planner_makes_each_robots_share_once_per_channel():
    # Three robots listen to three beacons in turn: the first plan is made whole (and shared
    # out for the second), and once each robot has heard each beacon no plan needs a share
    # made, however often they go round.
    beacons = [((4.0 * k, 0.0, 0.0), k + 1, slot, 1.0, -1, f"beacon{k}") for k in range(3) for slot in range(4)]
    robots = [((1.0 + k, 2.0, 0.0, 0.0), enhanced_layout(), 1, f"r{k}") for k in range(3)]
    tx, rx = transmissions(beacons), receivers(robots)
    planner = radio.DeliveryPlanner(Channels(), RSSI, LOSS)
    made = []
    real = radio.plan_deliveries

    def counted(*args):
        made.append(args[2].channel.tolist())  # the receivers it plans for: those with new shares
        return real(*args)

    with mock.patch("swarm.core.radio.planner.plan_deliveries", side_effect=counted):
        for turn in range(7):
            tuned = dataclasses.replace(rx, channel=np.array([1 + (k + turn) % 3 for k in range(3)], dtype=np.int64))
            plan = planner.plan(tx, tuned, turn)
            assert plans_equal(plan, real(Channels(), tx, tuned, turn, RSSI, LOSS))
            assert len(plan.robot) == 3 * 4
    assert made == [[1, 2, 3], [2, 3, 1], [3, 1, 2]]


@pytest.mark.parametrize(("rules", "reusable"), [
    (Channels(), True), (Channels(adjacent_leak=0.2, sir_threshold_db=3.0), True),
    (Channels(loss_probability=0.1), False), (Channels(max_range_m=5.0), False),
])
def test_a_plan_is_reusable_only_when_no_packet_can_be_lost_at_random_or_out_of_range(rules, reusable):
    tx = transmissions([((0, 0, 0), 1, 0, 1.0, -1, "beacon")])
    rx = receivers([((2, 0, 0, 0.3), enhanced_layout(), 1, "robot")])
    assert radio.plan_deliveries(rules, tx, rx, 0, RSSI, LOSS).reusable is reusable

def test_noise_depends_on_the_tick_and_the_seed():
    a, _ = one_link(tick=0)
    b, _ = one_link(tick=1)
    assert not np.array_equal(a.readings, b.readings)
    tx = transmissions([((0, 0, 0), 1, 0, 1.0, -1, "beacon")])
    rx = receivers([((2, 0, 0, 0.3), enhanced_layout(), 1, "robot")])
    c = receive(WebotsModel(), Channels(), tx, rx, 0, Stream(6, "rssi"), LOSS)
    assert not np.array_equal(a.readings, c.readings)
