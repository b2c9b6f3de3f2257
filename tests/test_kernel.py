"""Generated right-hand sides and RK4 ticks (steer_sil.plant.kernel) against the readable plants.

The fast path of every plant is generated from its kernel statements; the readable
composition of the subsystem functions stays the reference. Here the generated
``rhs`` and ``aux`` are held to the readable ones at random states and inputs (every
branch: bridge on and off, voltage limit, tyre stick/slide/plateau, end stops, loads),
and the generated ``tick`` to :func:`steer_sil.plant.integrate.rk4_steps` over the generated
``rhs``, bit for bit.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from steer_sil.plant import ebus, eps, tractor
from steer_sil.plant import induction_machine as im
from steer_sil.plant import inverter as inv
from steer_sil.plant import vehicle as vh
from steer_sil.plant.driver import SineReference
from steer_sil.plant.integrate import rk4_steps
from steer_sil.plant.kernel import (
    Kernel,
    compile_kernel,
    fast_callable,
    literal,
    merge_consts,
    substitute,
)

REL = 1e-9
"""Generated vs readable: the same equations, the arithmetic only regrouped."""


def _bits(v: float) -> bytes:
    return struct.pack("<d", v)


# -- the generator -----------------------------------------------------------------


@pytest.mark.parametrize("v", [0.1, -0.1, 1e-300, -1e300, 5e-324, -0.0, 0.0, 2.0 / 3.0, 7, -3])
def test_literal_evaluates_to_exactly_the_value(v: float) -> None:
    got = eval(literal(v))
    assert type(got) is type(v) and _bits(float(got)) == _bits(float(v))
    assert eval(f"2 ** {literal(v)}" if isinstance(v, int) else f"1.0 - {literal(v)}") == (
        2 ** v if isinstance(v, int) else 1.0 - v)


def test_literal_refuses_what_is_not_a_finite_number() -> None:
    with pytest.raises(ValueError, match=r"^kernel constants must be finite, got inf$"):
        literal(math.inf)
    with pytest.raises(TypeError, match=r"^kernel constants must be int or float, got True$"):
        literal(True)


def test_substitute_replaces_bare_names_only() -> None:
    src = "y = k * x + obj.k  # k is a gain\nz = kk - k\n"
    assert substitute(src, {"k": -2.5}) == "y = (-2.5) * x + obj.k  # k is a gain\nz = kk - (-2.5)\n"


def test_kernel_refuses_assignments_to_states_constants_and_reserved_names() -> None:
    def kern(body: str, **kw: object) -> Kernel:
        return Kernel("k", ("a",), ("da",), ("u0",), body, consts={"c": 1.0}, **kw)  # type: ignore[arg-type]

    with pytest.raises(ValueError, match=r"^Kernel 'k': the body assigns states a$"):
        kern("a = 1.0\nda = a")
    with pytest.raises(ValueError, match=r"^Kernel 'k': the body assigns constants c$"):
        kern("c = 2.0\nda = c")
    with pytest.raises(ValueError, match=r"^Kernel 'k': the body assigns inputs u0$"):
        kern("u0 = 2.0\nda = u0")
    with pytest.raises(ValueError, match=r"^Kernel 'k': b_0, ts reserved for the generated code$"):
        kern("ts = 1.0\nb_0 = 2.0\nda = ts")
    with pytest.raises(ValueError, match=r"^Kernel 'k': 1 states but 2 derivatives$"):
        Kernel("k", ("a",), ("a", "a"), (), "")
    with pytest.raises(ValueError, match=r"^kernel constant 'c' given twice: 1.0 and 2.0$"):
        merge_consts({"c": 1.0}, {"c": 2.0})


def test_tick_is_rk4_steps_bit_for_bit_and_integrates() -> None:
    k = Kernel("decay", ("y", "v"), ("v", "-w2 * y - d * v"), ("f",), "",
               consts={"w2": 4.0, "d": 0.3}, prelude="", sampled="", aux=("y",))
    kf = compile_kernel(k)
    x0 = [1.0, 0.0]
    got = kf.tick(0.0, 0.01, 100, x0, (0.0,))
    want = rk4_steps(kf.rhs, 0.0, x0, (0.0,), 0.01, 100)
    assert [_bits(a) for a in got] == [_bits(b) for b in want]
    # the damped oscillator y'' + 0.3 y' + 4 y = 0 after 1 s
    wd = math.sqrt(4.0 - 0.15**2)
    exact = math.exp(-0.15) * (math.cos(wd) + 0.15 / wd * math.sin(wd))
    assert got[0] == pytest.approx(exact, abs=1e-8)
    assert kf.aux(0.0, got, (0.0,)) == (got[0],)
    assert "def tick(" in kf.source and "4.0" in kf.source


def test_sampled_statement_is_evaluated_at_the_distinct_stage_times_only() -> None:
    seen: list[float] = []

    def drive(t: float) -> float:
        seen.append(t)
        return math.sin(t)

    k = Kernel("forced", ("y",), ("f - y",), (), "", sampled="f = drive(t)",
               namespace={"drive": drive})
    kf = compile_kernel(k)
    got = kf.tick(0.0, 0.1, 3, [0.0], ())
    assert seen == pytest.approx([0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3])  # 2n + 1
    seen.clear()
    want = rk4_steps(kf.rhs, 0.0, [0.0], (), 0.1, 3)
    assert len(seen) == 12 and _bits(got[0]) == _bits(want[0])


def test_fast_callable_binds_the_call_method_of_an_instance() -> None:
    ref = SineReference(90.0, 0.5)
    f = fast_callable(ref)
    assert f(0.3) == ref(0.3) and f.__self__ is ref  # type: ignore[attr-defined]
    assert fast_callable(math.sin) is math.sin


# -- the plants: generated vs readable -----------------------------------------------


def _rel_close(got: list[float], want: list[float], scale: list[float]) -> None:
    for i, (a, b, s) in enumerate(zip(got, want, scale)):
        assert abs(a - b) <= REL * max(abs(b), s), f"component {i}: {a!r} vs {b!r}"


def _eps_samples(rng: np.random.Generator, n: int) -> list[tuple[float, list[float], tuple]]:
    out = []
    for _ in range(n):
        x = [rng.uniform(-6, 6), rng.uniform(-10, 10), rng.uniform(-0.085, 0.085),
             rng.uniform(-0.5, 0.5), rng.uniform(-0.15, 0.15),
             *rng.uniform(-0.03, 0.03, 4), *rng.uniform(-8, 8, 2)]
        small = rng.uniform() < 0.5  # small current errors: the linear range of the PI
        cmd = (float(x[6] * 2e3 + rng.uniform(-1, 1) if small else rng.uniform(-60, 60)),
               float(rng.uniform(-100, 100)), float(rng.uniform(-600, 600)),
               bool(rng.uniform() < 0.8), float(rng.choice([0.0, 1.0, rng.uniform()])),
               float(rng.uniform(-3000, 3000)))
        out.append((float(rng.uniform(0, 3)), [float(v) for v in x], cmd))
    return out


def test_eps_generated_rhs_and_aux_equal_the_readable_ones() -> None:
    ref = SineReference(180.0, 0.25, start_s=0.5, fade_in_s=0.5)
    plant = eps.EpsPlant(reference=ref)
    c = plant._c
    kf = plant._kernel
    rng = np.random.default_rng(11)
    limited = set()
    for t, x, cmd in _eps_samples(rng, 400):
        dx, aux = eps._eval(t, x, cmd, ref, c)
        _rel_close(kf.rhs(t, x, cmd), dx, [1.0, 1.0, 1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3, 1e-3,
                                           1.0, 1.0])
        got = eps._Aux._make(kf.aux(t, x, cmd))
        assert got.limited == aux.limited
        limited.add(aux.limited)
        _rel_close(list(got[:-1]), list(aux[:-1]), [1e-3] * 11)
    assert limited == {True, False}


def test_ebus_generated_rhs_and_aux_equal_the_readable_ones() -> None:
    driver = ebus.TorqueStep(20.0, start_s=0.7, rise_s=0.1)
    plant = ebus.EbusPlant(driver=driver)
    c = plant._c
    kf = plant._kernel
    rng = np.random.default_rng(12)
    lock = math.radians(ebus.E19101.axle.lock_deg) * ebus.E19101.drive.i_k
    for _ in range(400):
        x = [float(v) for v in (
            *rng.uniform(-1.2 * lock, 1.2 * lock, 1), rng.uniform(-5, 5),
            *rng.uniform(-1.2 * lock, 1.2 * lock, 1), rng.uniform(-5, 5),
            *rng.uniform(-1.2 * lock, 1.2 * lock, 1), rng.uniform(-5, 5),
            *rng.uniform(-40, 40, 1), rng.uniform(-200, 200), rng.uniform(-0.4, 0.4),
            *rng.uniform(-2.0, 2.0, 4), *rng.uniform(-200, 200, 2))]
        cmd = (float(rng.uniform(-80, 80)), float(rng.uniform(-250, 250)),
               float(rng.uniform(-400, 400)), bool(rng.uniform() < 0.8))
        t = float(rng.uniform(0, 2))
        dx, aux = ebus._eval(t, x, cmd, driver, c)
        _rel_close(kf.rhs(t, x, cmd), dx, [1.0] * 9 + [1e-2] * 4 + [1.0] * 2)
        got = ebus._Aux._make(kf.aux(t, x, cmd))
        assert got.limited == aux.limited
        _rel_close(list(got[:-1]), list(aux[:-1]), [1e-3] * 11)


@pytest.mark.parametrize("load", [
    tractor.NO_LOAD, tractor.WheelLoadSpec(),
    tractor.WheelLoadSpec(scale=0.7, constant_Nm=300.0, amplitude_Nm=500.0, frequency_hz=0.4),
], ids=["none", "field", "field-sine"])
def test_tractor_generated_rhs_equals_the_composed_reference(load: tractor.WheelLoadSpec) -> None:
    rng = np.random.default_rng(13)
    p = tractor.MAGNUM_8920
    f = tractor._make_rhs(p, load)
    for _ in range(300):
        x = [float(v) for v in (
            rng.uniform(0, 2), rng.uniform(0, 2), rng.uniform(-4.5e-3, 4.5e-3),
            rng.uniform(-0.05, 0.05), rng.uniform(-1e5, 2.1e7), rng.uniform(-1e5, 2.1e7),
            math.radians(rng.uniform(-55, 55)), rng.uniform(-1, 1))]
        u = (float(rng.uniform(0, 1)), float(rng.uniform(0, 1)), float(rng.uniform(0, 20)))
        t = float(rng.uniform(0, 10))
        _rel_close(f(t, x, u), tractor.reference_rhs(t, x, u, p, load),
                   [1.0, 1.0, 1e-3, 1.0, 1e3, 1e3, 1.0, 1e-3])


def test_drive_rhs_equals_machine_and_regulator_functions() -> None:
    m, vi = im.BUS_100HP_575V, inv.BUS_575V_INVERTER
    g = inv.pi_gains(vi, m)
    drive = inv.make_drive_rhs(m, g, vi.u_max_V)
    rng = np.random.default_rng(14)
    for _ in range(200):
        psi = tuple(float(v) for v in rng.uniform(-2, 2, 4))
        zq, zd = (float(v) for v in rng.uniform(-300, 300, 2))
        ids, iqs, omega, omega_r = (float(v) for v in rng.uniform(-300, 300, 4))
        got = drive(*psi, zq, zd, ids, iqs, omega, omega_r, True)
        i_qs, i_ds, i_qr, i_dr = im.currents(*psi, m)
        u_q, u_d, dzq, dzd, _ = inv.voltage(iqs - i_qs, ids - i_ds, zq, zd, i_qs, i_ds, omega,
                                            g, vi.u_max_V)
        want = [*im.derivative(psi, u_q, u_d, omega, omega_r, m), dzq, dzd,
                im.torque(psi[2], psi[3], i_qr, i_dr, m.pole_pairs)]
        _rel_close(list(got), want, [1e-2] * 4 + [1.0, 1.0, 1e-2])
        off = drive(*psi, zq, zd, ids, iqs, omega, omega_r, False)
        assert off[6] == 0.0 and off[4] == -zq * 1e3
        assert off[0] == pytest.approx(m.L_m_H / m.L_r_H * off[2], rel=1e-12)


def _vehicle_samples(rng: np.random.Generator, n: int) -> list[tuple[list[float], tuple]]:
    out = []
    for _ in range(n):
        s = [float(v) for v in (*rng.uniform(-100, 100, 2), rng.uniform(-4, 4),
                                rng.choice([0.0, rng.uniform(-5, 40)]), rng.uniform(-3, 3),
                                rng.uniform(-1, 1), *rng.uniform(-0.3, 0.3, 2))]
        u = (float(rng.uniform(-0.2, 0.2)), float(rng.choice([0.0, rng.uniform(-2e4, 2e4)])))
        out.append((s, u))
    return out


def test_vehicle_generated_step_and_derivative_equal_the_readable_ones() -> None:
    kf = vh.kernel_functions(vh.TOURAN)
    for s, (delta, fx) in _vehicle_samples(np.random.default_rng(16), 300):
        want = vh.derivative(s, delta, fx, vh.TOURAN)
        assert [_bits(a) for a in kf.rhs(0.0, s, (delta, fx))] == [_bits(b) for b in want]
        assert _bits(kf.aux(0.0, s, (delta, fx))[0]) == _bits(want[4])
        nxt = kf.tick(0.0, 1e-3, 1, s, (delta, fx))
        assert [_bits(a) for a in nxt] == [_bits(b) for b in vh.step(s, delta, fx, 1e-3,
                                                                     vh.TOURAN)]


# -- the plants: generated tick vs rk4_steps over the generated rhs -------------------


def test_every_plant_tick_is_rk4_steps_bit_for_bit() -> None:
    rng = np.random.default_rng(15)
    ref = SineReference(180.0, 0.25, start_s=0.5, fade_in_s=0.5)
    p_eps = eps.EpsPlant(reference=ref)
    for t, x, cmd in _eps_samples(rng, 50):
        got = p_eps._tick(t, 0.00025, 4, x, cmd)
        want = rk4_steps(p_eps._kernel.rhs, t, x, cmd, 0.00025, 4)
        assert [_bits(a) for a in got] == [_bits(b) for b in want]
    p_bus = ebus.EbusPlant(driver=ebus.TorqueStep(20.0, start_s=0.7))
    x = [float(v) for v in rng.uniform(-0.5, 0.5, ebus.N_STATES)]
    for t in (0.0, 0.69995, 1.3):
        cmd = (40.0, 120.0, 190.0, True)
        got = p_bus._tick(t, 0.00025, 4, x, cmd)
        want = rk4_steps(p_bus._kernel.rhs, t, x, cmd, 0.00025, 4)
        assert [_bits(a) for a in got] == [_bits(b) for b in want]
    load = tractor.WheelLoadSpec(amplitude_Nm=500.0, frequency_hz=0.4)
    p_tr = tractor.TractorPlant(load=load)
    x = tractor.rest_state(theta_deg=12.0)
    x[2], x[7] = 1.5e-3, 0.2
    got = p_tr._tick(0.3, 0.0005, 2, x, (0.0, 0.6, 8.0))
    want = rk4_steps(tractor._make_rhs(tractor.MAGNUM_8920, load), 0.3, x, (0.0, 0.6, 8.0),
                     0.0005, 2)
    assert [_bits(a) for a in got] == [_bits(b) for b in want]


def test_anti_a_changed_constant_is_seen_by_the_comparison() -> None:
    """The comparison of the generated and readable eps right-hand sides can fail."""
    ref = SineReference(180.0, 0.25, start_s=0.5)
    plant = eps.EpsPlant(reference=ref)
    k = eps._kernel(plant._c, ref)
    wrong = compile_kernel(Kernel(k.name, k.states, k.derivatives, k.inputs, k.body,
                                  {**k.consts, "cz": k.consts["cz"] * 1.001}, k.prelude,
                                  k.sampled, k.namespace, k.aux))
    x = [0.1, 0.0, 0.003, 0.01, 0.02, 0.0, 0.02, 0.0, 0.02, 0.0, 0.0]
    cmd = (40.0, 10.0, 20.0, True, 1.0, 0.0)
    dx, _ = eps._eval(0.7, x, cmd, ref, plant._c)
    with pytest.raises(AssertionError, match="component 3"):
        _rel_close(wrong.rhs(0.7, x, cmd), dx, [1.0] * 11)
