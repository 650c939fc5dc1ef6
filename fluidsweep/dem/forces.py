"""Pair and wall forces: the contact geometry once per pair, composed with the scalar laws of
`fluidsweep.physics.contact` (PHYSICS.md 3, 4) and, in a wet scene, `fluidsweep.physics.bridges` (5).

Conventions: for a pair (a, b) the unit normal n points from b to a; v_n > 0 when they separate;
the contact-point velocity of a relative to b is v_a - v_b + n x (R_a w_a + R_b w_b); the
tangential spring xi (pair history) belongs to a, and the force on a is F_n n + F_t, on b its
opposite. The torque on either body is -R n x F_t with its own R (a sphere sliding on a floor comes
to pure rolling at 5/7 v0: tests/verification/test_verification.py).

The parameters are the records of `fluidsweep.dem.records`: `ContactParams` (E*, G*, c_n, c_t,
mu, mu_r) and, in a wet scene, `BridgeParams`. With mu_r > 0 every contact, with a particle or a
wall, also carries the rolling resistance torque (`_add_rolling`); with mu_r = 0 none of it runs.
A dry scene runs `pair_forces`, which has no bridge branch and
no bridge column in its history; a wet one runs `pair_forces_wet`.
"""

import math

import numpy as np
from numba import njit

from fluidsweep.physics.bridges import (
    bridge_constants,
    bridge_draws,
    capillary_fit_at_contact,
    capillary_force_at_contact,
    capillary_force_fit,
    lubrication_normal_coefficient,
    lubrication_tangential_coefficient,
    wall_bridge_radius,
    wall_lubrication_normal_coefficient,
    wall_lubrication_tangential_coefficient,
)
from fluidsweep.physics.contact import (
    coulomb_scale,
    hertz_stiffness,
    mindlin_stiffness,
    normal_force,
    rolling_cap_rate,
    rolling_torque,
    tangential_damping,
)

# The six walls, as (axis, side): side 0 is the plane at the low corner, 1 at the high corner.
WALL_NAMES = ("x0", "x1", "y0", "y1", "z0", "z1")
# The pair history's columns: 0-2 the tangential spring; wet, 3 the bridge flag; with a conserved
# liquid (`records.Film`) also 4 the bridge's volume V (m^3), 5 its rupture distance h_c (m), 6-8
# the Mikami fit's A, B, C and 9 Fhat(0) at its own Vhat (`physics.bridges.bridge_constants`).
HIST_DRY, HIST_WET, HIST_CONSERVED = 3, 4, 10
WALL_BRIDGE_WIDTH = 7  # records.WallBridges: flag, V, h_c, A, B, C, Fhat(0)


@njit(cache=True)
def _contact(nx, ny, nz, alpha, vcx, vcy, vcz, hist, row, r_star, m_star, dt, contact):
    """Force on body a of one contact; updates its tangential spring hist[row, 0:3] in place.

    Returns (fx, fy, fz, ftx, fty, ftz, f_n): total force, its tangential part and the normal force.

    The Coulomb limit is mu times the total (damped, clipped) normal force, as in LIGGGHTS and MFiX,
    not its elastic part as PHYSICS.md 4 writes: with the elastic part friction is capped low while
    damping loads the contact and still acts after the normal force has dropped to zero, so an
    oblique sliding impact misses the Coulomb impulse mu (1 + e) v_n by 7 % at e = 0.5
    (tests/verification/test_verification.py::test_oblique_impact_gross_sliding).
    """
    e_star, g_star, c_n, c_t, mu, _ = contact
    vn = vcx * nx + vcy * ny + vcz * nz
    vtx = vcx - vn * nx
    vty = vcy - vn * ny
    vtz = vcz - vn * nz
    k_n = hertz_stiffness(e_star, r_star)
    f_n = normal_force(alpha, vn, k_n, m_star, c_n)
    # keep the spring in the current tangent plane at its old length, then stretch it by v_t dt
    x0 = hist[row, 0]
    x1 = hist[row, 1]
    x2 = hist[row, 2]
    old2 = x0 * x0 + x1 * x1 + x2 * x2
    if old2 > 0.0:
        xin = x0 * nx + x1 * ny + x2 * nz
        x0 -= xin * nx
        x1 -= xin * ny
        x2 -= xin * nz
        new2 = x0 * x0 + x1 * x1 + x2 * x2
        scale = math.sqrt(old2 / new2) if new2 > 0.0 else 0.0
        x0 *= scale
        x1 *= scale
        x2 *= scale
    x0 += vtx * dt
    x1 += vty * dt
    x2 += vtz * dt
    k_t = mindlin_stiffness(g_star, r_star, alpha)
    eta_t = tangential_damping(alpha, g_star, r_star, m_star, c_t)
    ftx = -k_t * x0 - eta_t * vtx
    fty = -k_t * x1 - eta_t * vty
    ftz = -k_t * x2 - eta_t * vtz
    ft = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    s = coulomb_scale(ft, mu, f_n)
    if s < 1.0:  # sliding: the spring carries exactly the Coulomb force
        ftx *= s
        fty *= s
        ftz *= s
        x0 = -ftx / k_t
        x1 = -fty / k_t
        x2 = -ftz / k_t
    hist[row, 0] = x0
    hist[row, 1] = x1
    hist[row, 2] = x2
    return f_n * nx + ftx, f_n * ny + fty, f_n * nz + ftz, ftx, fty, ftz, f_n


@njit(cache=True)
def _rolling_cap(cache, mr2_a, mr2_b, dt):
    """`physics.contact.rolling_cap_rate` of two inertias m R^2 (mr2_b = 0: a wall), kept in
    cache = [mr2_a, mr2_b, rate] for the last pair met: a monodisperse bed computes it once."""
    if mr2_a != cache[0] or mr2_b != cache[1]:
        cache[0] = mr2_a
        cache[1] = mr2_b
        cache[2] = rolling_cap_rate(mr2_a, mr2_b, dt)
    return cache[2]


@njit(cache=True)
def _add_rolling(w, tq, a, b, nx, ny, nz, r_star, f_n, mu_r, cap_rate):
    """The rolling resistance of a contact (`physics.contact.rolling_torque`): -M on a and +M on b
    along the part of w_a - w_b normal to n; b < 0 is a wall (at rest, of infinite inertia)."""
    if b >= 0:
        rx = w[a, 0] - w[b, 0]
        ry = w[a, 1] - w[b, 1]
        rz = w[a, 2] - w[b, 2]
    else:
        rx = w[a, 0]
        ry = w[a, 1]
        rz = w[a, 2]
    along = rx * nx + ry * ny + rz * nz
    rx -= along * nx
    ry -= along * ny
    rz -= along * nz
    w_roll = math.sqrt(rx * rx + ry * ry + rz * rz)
    if w_roll == 0.0:
        return
    scale = rolling_torque(mu_r, r_star, f_n, w_roll, cap_rate)
    tq[a, 0] -= scale * rx
    tq[a, 1] -= scale * ry
    tq[a, 2] -= scale * rz
    if b >= 0:
        tq[b, 0] += scale * rx
        tq[b, 1] += scale * ry
        tq[b, 2] += scale * rz


@njit(cache=True)
def _contact_velocity(v, w, a, b, ra, rb, nx, ny, nz):
    """Velocity of a's surface point relative to b's: v_a - v_b + n x (R_a w_a + R_b w_b)."""
    sx = ra * w[a, 0] + rb * w[b, 0]
    sy = ra * w[a, 1] + rb * w[b, 1]
    sz = ra * w[a, 2] + rb * w[b, 2]
    return (v[a, 0] - v[b, 0] + ny * sz - nz * sy,
            v[a, 1] - v[b, 1] + nz * sx - nx * sz,
            v[a, 2] - v[b, 2] + nx * sy - ny * sx)


@njit(cache=True)
def _add_pair(f, tq, a, b, ra, rb, nx, ny, nz, fx, fy, fz, ftx, fty, ftz):
    """Force (fx, fy, fz) on a and its opposite on b; torque -R n x F_t on each (F_t its tangential part)."""
    f[a, 0] += fx
    f[a, 1] += fy
    f[a, 2] += fz
    f[b, 0] -= fx
    f[b, 1] -= fy
    f[b, 2] -= fz
    cx = ny * ftz - nz * fty
    cy = nz * ftx - nx * ftz
    cz = nx * fty - ny * ftx
    tq[a, 0] -= ra * cx
    tq[a, 1] -= ra * cy
    tq[a, 2] -= ra * cz
    tq[b, 0] -= rb * cx
    tq[b, 1] -= rb * cy
    tq[b, 2] -= rb * cz


@njit(cache=True)
def pair_forces(x, v, w, radius, mass, pairs, hist, f, tq, contact, dt, n_own):
    """Add the contact forces of every pair in the list to f and tq (the dry kernel).

    Pairs out of contact have their spring reset. A pair is counted (contacts, worst overlap) only
    where its first particle is owned (local index < n_own; all are in a serial run), so that a
    pair that two MPI slabs both compute counts once.
    Returns (largest overlap / smaller diameter, a particle of that contact, contacts).
    """
    roll = np.full(3, -1.0)  # `_rolling_cap`'s cache
    worst = 0.0
    who = -1
    contacts = 0
    for p in range(pairs.shape[0]):
        a = pairs[p, 0]
        b = pairs[p, 1]
        dx = x[a, 0] - x[b, 0]
        dy = x[a, 1] - x[b, 1]
        dz = x[a, 2] - x[b, 2]
        ra = radius[a]
        rb = radius[b]
        sum_r = ra + rb
        d2 = dx * dx + dy * dy + dz * dz
        if d2 >= sum_r * sum_r:
            if hist[p, 0] != 0.0 or hist[p, 1] != 0.0 or hist[p, 2] != 0.0:
                hist[p, 0] = 0.0
                hist[p, 1] = 0.0
                hist[p, 2] = 0.0
            continue
        dist = math.sqrt(d2)
        alpha = sum_r - dist
        inv = 1.0 / dist
        nx = dx * inv
        ny = dy * inv
        nz = dz * inv
        vcx, vcy, vcz = _contact_velocity(v, w, a, b, ra, rb, nx, ny, nz)
        r_star = ra * rb / sum_r
        m_star = mass[a] * mass[b] / (mass[a] + mass[b])
        fx, fy, fz, ftx, fty, ftz, f_n = _contact(
            nx, ny, nz, alpha, vcx, vcy, vcz, hist, p, r_star, m_star, dt, contact
        )
        _add_pair(f, tq, a, b, ra, rb, nx, ny, nz, fx, fy, fz, ftx, fty, ftz)
        if contact.mu_r > 0.0:
            cap = _rolling_cap(roll, mass[a] * ra * ra, mass[b] * rb * rb, dt)
            _add_rolling(w, tq, a, b, nx, ny, nz, r_star, f_n, contact.mu_r, cap)
        if a >= n_own:
            continue
        ratio = alpha / (2.0 * min(ra, rb))
        if ratio > worst:
            worst = ratio
            who = a
        contacts += 1
    return worst, who, contacts


@njit(cache=True)
def _lubrication(c_t, c_n, vcx, vcy, vcz, vn, nx, ny, nz, m_pair, dt):
    """The lubrication of a bridge of coefficients c_t and c_n (eqs 2-18, 2-19): the tangential
    force (lx, ly, lz) = -c_t v_t on a and the normal damper's force along n,
    -c_n / (1 + c_n dt / (2 m*)) v_n: the damper at the end-of-step velocity of the closing half
    kick (implicit for the pair), so that the per-step decay is (1 - b/2) / (1 + b/2),
    b = c_n dt / m*, second order and stable for any b, instead of the explicit 1 - b."""
    lx = -c_t * (vcx - vn * nx)
    ly = -c_t * (vcy - vn * ny)
    lz = -c_t * (vcz - vn * nz)
    return lx, ly, lz, c_n / (1.0 + 0.5 * c_n * dt / m_pair) * vn


@njit(cache=True)
def _floored(r_bridge, mu_l, s_o):
    """(R, c_t, c_n) of a bridge of radius R at the floor h <= S_o: the laws at h_eff = S_o."""
    return (r_bridge, lubrication_tangential_coefficient(s_o, r_bridge, mu_l, s_o),
            lubrication_normal_coefficient(s_o, r_bridge, mu_l, s_o))


@njit(cache=True)
def pair_forces_wet(x, v, w, radius, mass, pairs, hist, f, tq, contact, bridge, film, dt, n_own):
    """Contact plus liquid-bridge forces of every pair (PHYSICS.md 5); hist[p, 3] = 1 marks a bridge.

    A bridge forms when the pair touches (separation h <= 0) (a wall's: `_wall_bridge`), and lasts while
    h <= h_c = R (0.62 theta + 0.99) Vhat^0.34 (eq 2-17, R the harmonic mean radius); after
    rupture the pair is dry until it touches again. While it lasts it adds, along n, the capillary
    pull F_c(h) (eqs 2-15, 2-16) and the normal lubrication -c_n(h) v_n (eq 2-18), and the
    tangential lubrication -c_t(h) v_t (eq 2-19) with its torque, h floored at S_o in both. While
    the particles overlap (h < 0) both lubrication coefficients are multiplied by
    bridge.contact_lubrication (scene key liquid.contact_lubrication: 1 "floored", 0 "off",
    stiffness_scale^0.4 "scaled"); at 0 <= h <= S_o they keep the floored value. Where that factor
    is not 1 the damper jumps at h = 0 (by c_n(S_o) v_n), sampled once per step like the bridge's
    own switch-on at formation (F_c(0)): a first-order error at each crossing
    (tests/verification/test_wet_softening.py). The normal damper acts on the pair's velocity at the
    end of the step (`_lubrication`): Crank-Nicolson for the pair, so the lubrication loss is
    second order in dt.
    `bridge` is `Liquid.bridge_params()`, a `records.BridgeParams`.

    With a conserved liquid (`film` a `records.Film`, else None: pruned at compile time) each
    bridge has its own volume, drawn from both particles' liquid when it forms (`_form_bridge`; a
    pair with no liquid between them forms none and stays a dry contact) and given back half to
    each at rupture; its rupture distance and fit coefficients (columns 4-9, `HIST_CONSERVED`) are
    computed once then, and the step's draws and returns reach the particles after the loops
    (`settle_film`).

    The cost (bench effects): an overlapping pair's capillary force is the fit's contact value, one
    product of the constant exp(B) + C computed before the loop, and with the factor 0 (the
    default "off") it has no lubrication to compute; at h <= S_o the lubrication coefficients are
    the floored ones, kept for the last bridge radius met (one radius in a monodisperse bed). The
    exponential and the logarithm run only for the bridges that stretch (h > 0, h > S_o). The
    harmonic bridge radius is 2 R* (bit for bit 2 R_a R_b / (R_a + R_b): the factor 2 is exact).
    Each value is the one the laws give evaluated at every pair (tests/unit/test_bridges.py, on
    random pairs).

    The Verlet list must reach R_a + R_b + h_c + skin so that a bridge cannot leave it unseen.
    Counting (contacts, bridges, worst overlap) is as in `pair_forces`, over owned first particles.
    Returns (worst overlap ratio, its particle, contacts, bridges formed, bridges ruptured).
    """
    gamma, mu_l, s_o, hc_factor, fa, fb, fc, in_contact = bridge
    fit_contact = capillary_fit_at_contact(fb, fc)
    # the lubrication coefficients at the floor h_eff = S_o, of the last bridge radius met
    r_floor, c_t_floor, c_n_floor = -1.0, 0.0, 0.0
    roll = np.full(3, -1.0)  # `_rolling_cap`'s cache
    worst = 0.0
    who = -1
    contacts = 0
    formed = 0
    ruptured = 0
    for p in range(pairs.shape[0]):
        a = pairs[p, 0]
        b = pairs[p, 1]
        dx = x[a, 0] - x[b, 0]
        dy = x[a, 1] - x[b, 1]
        dz = x[a, 2] - x[b, 2]
        ra = radius[a]
        rb = radius[b]
        sum_r = ra + rb
        d2 = dx * dx + dy * dy + dz * dz
        bridged = hist[p, 3] != 0.0
        if d2 >= sum_r * sum_r:
            if hist[p, 0] != 0.0 or hist[p, 1] != 0.0 or hist[p, 2] != 0.0:
                hist[p, 0] = 0.0
                hist[p, 1] = 0.0
                hist[p, 2] = 0.0
            if not bridged and d2 > sum_r * sum_r:
                continue
        dist = math.sqrt(d2)
        h = dist - sum_r
        r_star = ra * rb / sum_r
        r_bridge = 2.0 * r_star  # bridge_radius(ra, rb), bit for bit
        counted = a < n_own
        liquidless = False  # a conserved liquid's pair that has none: a dry contact
        if bridged:
            if film is not None:
                h_c = hist[p, 5]
            else:
                h_c = hc_factor * r_bridge
            if h > h_c:
                hist[p, 3] = 0.0
                ruptured += counted
                if film is not None:
                    _rupture_bridge(film, hist, p, a, b)
                continue
        elif film is None:
            hist[p, 3] = 1.0
            formed += counted
        elif _form_bridge(film, hist, p, a, b, ra, rb, r_bridge):
            formed += counted
        else:
            liquidless = True
            if h >= 0.0:
                continue
        inv = 1.0 / dist
        nx = dx * inv
        ny = dy * inv
        nz = dz * inv
        vcx, vcy, vcz = _contact_velocity(v, w, a, b, ra, rb, nx, ny, nz)
        vn = vcx * nx + vcy * ny + vcz * nz
        m_pair = mass[a] * mass[b] / (mass[a] + mass[b])
        if h < 0.0:
            fx, fy, fz, ftx, fty, ftz, f_nc = _contact(
                nx, ny, nz, -h, vcx, vcy, vcz, hist, p, r_star, m_pair, dt, contact
            )
            if contact.mu_r > 0.0:
                cap = _rolling_cap(roll, mass[a] * ra * ra, mass[b] * rb * rb, dt)
                _add_rolling(w, tq, a, b, nx, ny, nz, r_star, f_nc, contact.mu_r, cap)
            ratio = -h / (2.0 * min(ra, rb))
            if counted and ratio > worst:
                worst = ratio
                who = a
            contacts += counted
            if liquidless:
                _add_pair(f, tq, a, b, ra, rb, nx, ny, nz, fx, fy, fz, ftx, fty, ftz)
                continue
            if film is not None:
                f_n = -capillary_force_at_contact(r_bridge, gamma, hist[p, 9])
            else:
                f_n = -capillary_force_at_contact(r_bridge, gamma, fit_contact)
            lx = ly = lz = 0.0
            if in_contact != 0.0:
                if r_bridge != r_floor:
                    r_floor, c_t_floor, c_n_floor = _floored(r_bridge, mu_l, s_o)
                lx, ly, lz, damper = _lubrication(in_contact * c_t_floor, in_contact * c_n_floor, vcx, vcy,
                                                  vcz, vn, nx, ny, nz, m_pair, dt)
                f_n -= damper
            _add_pair(f, tq, a, b, ra, rb, nx, ny, nz, fx + f_n * nx + lx, fy + f_n * ny + ly,
                      fz + f_n * nz + lz, ftx + lx, fty + ly, ftz + lz)
        else:
            if h > s_o:
                c_t = lubrication_tangential_coefficient(h, r_bridge, mu_l, s_o)
                c_n = lubrication_normal_coefficient(h, r_bridge, mu_l, s_o)
            else:
                if r_bridge != r_floor:
                    r_floor, c_t_floor, c_n_floor = _floored(r_bridge, mu_l, s_o)
                c_t, c_n = c_t_floor, c_n_floor
            lx, ly, lz, damper = _lubrication(c_t, c_n, vcx, vcy, vcz, vn, nx, ny, nz, m_pair, dt)
            if film is not None:
                f_c = capillary_force_fit(h, r_bridge, gamma, hist[p, 6], hist[p, 7], hist[p, 8])
            else:
                f_c = capillary_force_fit(h, r_bridge, gamma, fa, fb, fc)
            f_n = -f_c - damper
            _add_pair(f, tq, a, b, ra, rb, nx, ny, nz, f_n * nx + lx, f_n * ny + ly, f_n * nz + lz,
                      lx, ly, lz)
    return worst, who, contacts, formed, ruptured


@njit(cache=True)
def _keep_bridge(table, row, first, volume, radius, contact_angle):
    """A new bridge of this volume and bridge radius in table[row]: the flag in column `first`, then
    its volume, h_c, A, B, C and Fhat(0) (`physics.bridges.bridge_constants`)."""
    h_c, fa, fb, fc, fit_contact = bridge_constants(volume, radius, contact_angle)
    table[row, first] = 1.0
    table[row, first + 1] = volume
    table[row, first + 2] = h_c
    table[row, first + 3] = fa
    table[row, first + 4] = fb
    table[row, first + 5] = fc
    table[row, first + 6] = fit_contact


@njit(cache=True)
def _form_bridge(film, hist, p, a, b, ra, rb, r_bridge):
    """Form pair p's bridge from the liquid a and b carried at the start of the step
    (`physics.bridges.bridge_draws`, at most liquid.bridge_volume R^3) and keep its volume, rupture
    distance and fit coefficients in hist[p, 4:10]; the draws go to film.change. False (nothing
    formed) where the pair has no liquid."""
    da, db = bridge_draws(film.liquid[a], film.liquid[b], ra, rb, film.max_volume * r_bridge ** 3)
    volume = da + db
    if volume <= 0.0:
        return False
    _keep_bridge(hist, p, 3, volume, r_bridge, film.contact_angle)
    film.change[a] -= da
    film.change[b] -= db
    return True


@njit(cache=True)
def _rupture_bridge(film, hist, p, a, b):
    """Pair p's bridge has ruptured: half its liquid back to each particle (the even split of
    LIGGGHTS and of Mani et al. 2015), its columns cleared."""
    half = 0.5 * hist[p, 4]
    film.change[a] += half
    film.change[b] += half
    for k in range(3, hist.shape[1]):
        hist[p, k] = 0.0


@njit(cache=True)
def settle_film(film, n_own):
    """The step's draws and returns (film.change) into the owned particles' liquid, then cleared:
    after every pair and wall of the step, so that each bridge drew on the liquid of the step's
    start, whatever the order of the pairs or the number of ranks.

    A particle whose bridges of the step claimed more than it held is left with 0, and what that
    creates, -(liquid + change), is added to its film.deficit. The film-cap shares of the bridges
    that form at once on one sphere sum to at most 1 only where their cones are disjoint, as for
    equal spheres; a small sphere pinched by much larger ones (their cones overlap), or one with
    large overlaps, can be claimed above all of it (README "Conserved liquid"). The bridges keep
    their volumes: shrinking them instead would make a pair's volume depend on the particle's
    other pairs, which a rank holding it as a ghost does not see. So the step stays independent
    of the pair order and of the ranks (the owner sees all of a particle's pairs), and where no
    particle is overdrawn it is the step without the floor, bit for bit, the liquid conserved."""
    liquid, change, deficit = film.liquid, film.change, film.deficit
    for i in range(n_own):
        left = liquid[i] + change[i]
        if left < 0.0:
            deficit[i] -= left
            left = 0.0
        liquid[i] = left
    change[:] = 0.0


@njit(cache=True)
def _wall_velocity(v, w, i, r, nx, ny, nz):
    """Velocity of particle i's surface point at a wall of inward normal n: v + n x (R w)."""
    sx = r * w[i, 0]
    sy = r * w[i, 1]
    sz = r * w[i, 2]
    return v[i, 0] + ny * sz - nz * sy, v[i, 1] + nz * sx - nx * sz, v[i, 2] + nx * sy - ny * sx


@njit(cache=True)
def _wall(i, k, alpha, nx, ny, nz, x, v, w, radius, mass, wall_hist, f, tq, contact, dt, roll):
    """Add the force of wall k (overlap alpha, inward normal n) on particle i (roll: the wall
    kernel's `_rolling_cap` cache)."""
    r = radius[i]
    vcx, vcy, vcz = _wall_velocity(v, w, i, r, nx, ny, nz)
    fx, fy, fz, ftx, fty, ftz, f_n = _contact(
        nx, ny, nz, alpha, vcx, vcy, vcz, wall_hist, 6 * i + k, r, mass[i], dt, contact
    )
    if contact.mu_r > 0.0:
        cap = _rolling_cap(roll, mass[i] * r * r, 0.0, dt)
        _add_rolling(w, tq, i, -1, nx, ny, nz, r, f_n, contact.mu_r, cap)
    f[i, 0] += fx
    f[i, 1] += fy
    f[i, 2] += fz
    tq[i, 0] -= r * (ny * ftz - nz * fty)
    tq[i, 1] -= r * (nz * ftx - nx * ftz)
    tq[i, 2] -= r * (nx * fty - ny * ftx)


@njit(cache=True)
def wall_candidates(x, radius, walls, lo, hi, skin):
    """The (particle, wall) pairs closer than R + skin: the Verlet list of the walls.

    Built with the pair list; a particle that touched a wall in the last step is always in it, so
    springs outside the list are zero and only the list is visited each step.
    """
    out = np.empty((x.shape[0] * 6, 2), dtype=np.int32)
    m = 0
    for i in range(x.shape[0]):
        reach = radius[i] + skin
        for k in range(6):
            if not walls[k]:
                continue
            axis = k >> 1
            gap = hi[axis] - x[i, axis] if k & 1 else x[i, axis] - lo[axis]
            if gap < reach:
                out[m, 0] = i
                out[m, 1] = k
                m += 1
    return out[:m].copy()


@njit(cache=True)
def _wall_bridge(i, k, h, nx, ny, nz, v, w, r, m, f, tq, wet, bridge, film, dt):
    """The bridge of particle i with wall k (gap h, inward normal n), liquid.wall_bridges: formed
    when the particle touches the wall (h <= 0), of volume bridge_volume (2 R)^3, or with a
    conserved liquid (`film`) the film on the hemisphere facing the wall, half the particle's
    liquid at the step's start, at most that volume and at most what the step's earlier bridges
    left it (two walls' hemispheres overlap in a corner), none without liquid; ruptured beyond its
    h_c (its liquid back to the particle: the wall holds none). While it lasts: the capillary pull
    of the pair law at R_b = 2 R and its own Vhat = V / R_b^3 (`physics.bridges.wall_bridge_radius`),
    and the sphere-plane lubrication, normal (Brenner 1961) as the pair's Crank-Nicolson damper
    with m* = m, tangential (Goldman, Cox & Brenner 1967) with its torque, h floored at S_o and
    both times bridge.contact_lubrication while the particle overlaps the wall."""
    state, row = wet.state, 6 * i + k
    r_b = wall_bridge_radius(r)
    if state[row, 0] != 0.0:
        if h > state[row, 2]:
            if film is not None:
                film.change[i] += state[row, 1]
            state[row, :] = 0.0
            wet.counts[1] += 1
            return
    else:
        if h > 0.0:
            return
        volume = wet.bridge_volume * r_b * r_b * r_b
        if film is not None:
            volume = min(volume, 0.5 * film.liquid[i], film.liquid[i] + film.change[i])
            if volume <= 0.0:
                return
            film.change[i] -= volume
        _keep_bridge(state, row, 0, volume, r_b, wet.contact_angle)
        wet.counts[0] += 1
    gamma, mu_l, s_o, _, _, _, _, in_contact = bridge
    if h < 0.0:
        pull = capillary_force_at_contact(r_b, gamma, state[row, 6])
        factor = in_contact
    else:
        pull = capillary_force_fit(h, r_b, gamma, state[row, 3], state[row, 4], state[row, 5])
        factor = 1.0
    lx = ly = lz = damper = 0.0
    if factor != 0.0:  # not the overlap's lubrication of liquid.contact_lubrication "off"
        vcx, vcy, vcz = _wall_velocity(v, w, i, r, nx, ny, nz)
        vn = vcx * nx + vcy * ny + vcz * nz
        c_t = factor * wall_lubrication_tangential_coefficient(h, r, mu_l, s_o)
        c_n = factor * wall_lubrication_normal_coefficient(h, r, mu_l, s_o)
        lx, ly, lz, damper = _lubrication(c_t, c_n, vcx, vcy, vcz, vn, nx, ny, nz, m, dt)
    f_n = -pull - damper
    f[i, 0] += f_n * nx + lx
    f[i, 1] += f_n * ny + ly
    f[i, 2] += f_n * nz + lz
    tq[i, 0] -= r * (ny * lz - nz * ly)
    tq[i, 1] -= r * (nz * lx - nx * lz)
    tq[i, 2] -= r * (nx * ly - ny * lx)


@njit(cache=True)
def wall_forces(x, v, w, radius, mass, wall_hist, wall_list, lo, hi, f, tq, contact, dt, wet, bridge, film):
    """Add the forces of the plane walls on the candidates of `wall_list` (wall k in WALL_NAMES order).

    A wall is a flat body of the particles' material with infinite mass and radius: R* = R, m* = m.
    wall_hist is (n * 6, 3): the spring of particle i against wall k in row 6 i + k. With wall
    bridges (`wet` a `records.WallBridges`, else None: pruned at compile time) each candidate's
    bridge acts first (`_wall_bridge`, with `bridge` the `records.BridgeParams` and `film` the
    conserved liquid or None).
    Returns (largest overlap / diameter, its particle, contacts).
    """
    roll = np.full(3, -1.0)  # `_rolling_cap`'s cache
    worst = 0.0
    who = -1
    contacts = 0
    for c in range(wall_list.shape[0]):
        i = wall_list[c, 0]
        k = wall_list[c, 1]
        r = radius[i]
        axis = k >> 1
        gap = hi[axis] - x[i, axis] if k & 1 else x[i, axis] - lo[axis]
        row = 6 * i + k
        if wet is not None:
            out = -1.0 if k & 1 else 1.0
            _wall_bridge(i, k, gap - r, out if axis == 0 else 0.0, out if axis == 1 else 0.0,
                         out if axis == 2 else 0.0, v, w, r, mass[i], f, tq, wet, bridge, film, dt)
        if gap >= r:
            wall_hist[row, 0] = 0.0
            wall_hist[row, 1] = 0.0
            wall_hist[row, 2] = 0.0
            continue
        sign = -1.0 if k & 1 else 1.0
        alpha = r - gap
        _wall(i, k, alpha, sign if axis == 0 else 0.0, sign if axis == 1 else 0.0,
              sign if axis == 2 else 0.0, x, v, w, radius, mass, wall_hist, f, tq, contact, dt, roll)
        ratio = alpha / (2.0 * r)
        if ratio > worst:
            worst = ratio
            who = i
        contacts += 1
    return worst, who, contacts


def form_bridges(x, radius, pairs, hist, tolerance, n_own, film=None) -> int:
    """Bridge (hist[p, 3] = 1) every listed pair whose surface separation h = |x_a - x_b| - R_a - R_b
    is at most `tolerance`: the liquid added to a bed at rest (liquid.added_at = "gas"); with a
    conserved liquid (`film`) each from the liquid the particles hold now, as `pair_forces_wet`
    forms them, and only where there is some.
    Returns the bridges formed, counted over owned first particles as in `pair_forces_wet`."""
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    h = np.sqrt((d * d).sum(axis=1)) - radius[pairs[:, 0]] - radius[pairs[:, 1]]
    new = (h <= tolerance) & (hist[:, 3] == 0.0)
    if film is None:
        hist[new, 3] = 1.0
        return int(np.count_nonzero(new & (pairs[:, 0] < n_own)))
    return _form_bridges_conserved(radius, pairs, hist, np.nonzero(new)[0], film, n_own)


@njit(cache=True)
def _form_bridges_conserved(radius, pairs, hist, rows, film, n_own):
    formed = 0
    for p in rows:
        a, b = pairs[p, 0], pairs[p, 1]
        ra, rb = radius[a], radius[b]
        if _form_bridge(film, hist, p, a, b, ra, rb, 2.0 * (ra * rb / (ra + rb))):
            formed += a < n_own
    settle_film(film, n_own)
    return formed
