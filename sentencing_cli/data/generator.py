"""``sentencing sample``: a realistic synthetic table of intentional-injury cases, with its oracle.

The generator follows the three stages of the sentencing guidelines (``docs/domain.md``
section 2) on top of the Article 234 tiers (section 1). Every default below is a module constant;
the source of each is given beside it (``D1`` = docs/domain.md section 1, ``D2`` = section 2,
``D3`` = section 3; "assumed" = a plausible value chosen here, not taken from a source).

**Cases.** Judgment dates from 2019-01-01 to 2024-12-31, drawn per day with weekends, the two
weeks after each Spring Festival and the COVID-19 stop of early 2020 at reduced weight (assumed);
the table is written in replay order (date, then ``case_id``; ids ``SYN-000000001`` ... are
increasing). Provinces by their 2020 census population (31 mainland divisions). Tier (assumed
shares): minor 80%, serious 16%, grave by death 3%, grave by cruel means with severe disability
(grades 1-6) 1% (D1). Victim counts, disability grades, age, sex and the 14 circumstances are drawn
with the frequencies in ``_P_*`` below (assumed). The share of plea leniency (认罪认罚) rises
logistically from about 20% in early 2019 to about 90% in 2024, each province with its own lag of
0 to 1 year (D2: "spread nationwide from 2019 on"). Each province also has a severity factor in
[0.92, 1.08] (regional differences; assumed, fixed for all seeds).

**Mean sentence** ``m`` in months, before noise (the "mechanism"):

1. starting point ``S`` by tier (D2 stage 1, midpoints): minor 12 (older text 6-18), serious 48
   (3-5 years), grave by death 138 (10-13 years), grave by cruel means 132 (older text 10-12);
2. baseline ``B`` (D2 stage 2): ``S`` + 1.5 per slight injury, + 4.5 per further minor injury,
   + 18 per further serious injury, + 36 per further death (assumed), + 2 per disability grade
   from 10 up to 7 and + 9 per grade from 6 up to 1; then x 1.10 with a weapon (local rules);
3. adjustments (D2 stage 3, midpoints of the ranges): first multiplied, minority (age 14-15
   x 0.55, 16-17 x 0.70), age 75+ x 0.75, attempt x 0.60, accessory x 0.65; then the mitigating
   percentages add up: surrender 25%, confession 12% (without surrender), court plea 5% (without
   plea leniency), compensation and forgiveness 25% / compensation only 15% / forgiveness only
   10%, reconciliation 35% (instead of the compensation terms if larger), victim at fault 10%,
   plea leniency 12%; capped at 60% (D2: "up to -60% combined"); prior record +5%. Recidivism
   adds ``max(3, 0.25 B')`` months (D2: +10 to 40%, at least 3 months). Finally times the
   province's severity factor.

**Noise, rounding, clipping.** ``Y = clip(floor(m + e + 0.5), L', U)`` with ``e ~ N(0, s^2)``,
``s = 1.5 + 0.10 m`` (judicial discretion growing with the sentence; D2), ``U`` the tier's
ceiling and ``L'`` the tier's floor ``L`` (D1: 1, 36, 120), except that a serious or grave case
with at least 30% mitigation is sentenced below the floor (减轻处罚, Criminal Law Articles 63 and
67) with probability 15% when it has a statutory ground (surrender, accessory, attempt,
minority), never without one (Article 63(2) allows it only with the Supreme People's Court's
approval, far too rare to model); then ``L'`` is the floor of the next lower range (6 for
serious, 36 for grave): the few cases below ``L_k`` (D1). ``sentencing validate`` accepts exactly
these as lawful mitigation, so a generated table validates without warnings.

**Oracle** (``true_mean_months``): the exact mean of that distribution of ``Y`` given the case,
``E[Y] = (1 - q) E[clip(R, L, U)] + q E[clip(R, L63, U)]``, ``R = floor(m + e + 0.5)``, ``q`` the
special-mitigation probability, each term a sum over the integer outcomes,
``E[clip(R, a, b)] = a + sum_{j=a}^{b-1} Phi((m - j - 0.5) / s)``, computed in closed form as
``m`` plus the two tail sums beyond ``a`` and ``b`` (Euler-Maclaurin; see ``_clip_round_mean``),
to a few 1e-13 months. Rounded to 4 decimals. It is the optimal predictor of
``sentence_months`` in mean squared error given everything the row says.

**Outcomes without a month term** (drawn independently of ``e``, so the oracle above is also the
mean given that a term is imposed): grave cases get life imprisonment with probability 5% (+10%
with two deaths or cruel means, +5% for recidivists) and death with probability 1% (+3% with two
deaths; three in four with a two-year reprieve, written ``suspended = true``); minor cases are
exempted from punishment with probability 3% with at least 35% mitigation, else 0.3% (D3). Their
``sentence_months`` and ``true_mean_months`` are empty. Terms under 6 months are detention
(fixed-term imprisonment starts at 6 months), 15% of 6-month terms too; 2% of minor-tier terms of
3 to 24 months are public surveillance; suspended sentences (缓刑) go to fixed terms up to 36 months
and detention without recidivism, with probability 10% + 30% forgiveness + 20% reconciliation
+ 10% surrender + 10% plea leniency - 15% for terms over 24 months (D1, D3; assumed).
``statutory_min_months`` and ``statutory_max_months`` are the tier bounds.

**Determinism.** ``numpy.random.default_rng`` seeded with ``[seed, 0]`` for the day counts and
``[seed, 1 + c]`` for chunk ``c`` of 100,000 cases, so output is byte-identical for the same
seed, any amount of memory and any number of threads (chunks are generated side by side, written
in order); CSV has fixed formatting, Parquet fixed writer options.

>>> t = next(generate(5, seed=1))
>>> t.num_rows, t.column_names[:3]
(5, ['case_id', 'judgment_date', 'sentence_months'])
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import date
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from sentencing_cli.data.coerce import ROW_COLUMN, canonical_arrow_schema
from sentencing_cli.data.sniff import detect_format
from sentencing_cli.data.tiers import TIER_BOUNDS
from sentencing_cli.errors import DataError, OutputExistsError

GENERATOR_VERSION = "2"  # 2 (#13): no term below the floor without a statutory ground
CHUNK = 100_000
FIRST_DAY = date(2019, 1, 1)
LAST_DAY = date(2024, 12, 31)

# 31 mainland provincial divisions, 2020 census population in millions (National Bureau of
# Statistics, Seventh National Population Census communique).
PROVINCES: tuple[tuple[str, float], ...] = (
    ("Guangdong", 126.0), ("Shandong", 101.5), ("Henan", 99.4), ("Jiangsu", 84.7),
    ("Sichuan", 83.7), ("Hebei", 74.6), ("Hunan", 66.4), ("Zhejiang", 64.6), ("Anhui", 61.0),
    ("Hubei", 57.8), ("Guangxi", 50.1), ("Yunnan", 47.2), ("Jiangxi", 45.2), ("Liaoning", 42.6),
    ("Fujian", 41.5), ("Shaanxi", 39.5), ("Guizhou", 38.6), ("Shanxi", 34.9),
    ("Chongqing", 32.1), ("Heilongjiang", 31.9), ("Xinjiang", 25.9), ("Shanghai", 24.9),
    ("Gansu", 25.0), ("Inner Mongolia", 24.0), ("Jilin", 24.1), ("Beijing", 21.9),
    ("Tianjin", 13.9), ("Hainan", 10.1), ("Ningxia", 7.2), ("Qinghai", 5.9), ("Tibet", 3.6),
)  # fmt: skip
# Regional factors, fixed for every seed: severity in [0.92, 1.08], plea-leniency lag in [0, 1].
_REGION = np.random.default_rng(234).random((len(PROVINCES), 2))
REGION_SEVERITY = 0.92 + 0.16 * _REGION[:, 0]
REGION_PLEA_LAG = _REGION[:, 1]

# Spring Festival (first day) of each year; the two weeks from it have weight 0.3 (assumed).
SPRING_FESTIVAL = (
    "2019-02-05",
    "2020-01-25",
    "2021-02-12",
    "2022-02-01",
    "2023-01-22",
    "2024-02-10",
)
WEEKEND_WEIGHT = 0.08
COVID_STOP = ("2020-01-24", "2020-03-31")
COVID_WEIGHT = 0.35

P_TIER = (0.80, 0.16, 0.03, 0.01)  # minor, serious, grave by death, grave by cruel means
START_POINT = (12.0, 48.0, 138.0, 132.0)  # D2 stage 1 midpoints, months
# The statutory bounds of each generated kind (minor, serious, grave by death, grave by cruel
# means): the Article 234 tier bounds of data/tiers.py, not retyped here.
_KIND_TIER = ("minor", "serious", "grave", "grave")
TIER_FLOOR = np.array([TIER_BOUNDS[t][0] for t in _KIND_TIER])
TIER_CEIL = np.array([TIER_BOUNDS[t][1] for t in _KIND_TIER])
ART63_FLOOR = np.array([1.0, 6.0, 36.0, 36.0])  # next lower range's floor
# With / without a statutory ground for mitigation below the floor. Without one (Article 63(2),
# Supreme People's Court approval) it is practically never done: 0 (was 3% before #13).
P_ART63 = (0.15, 0.0)
NOISE_SD = (1.5, 0.10)  # s = 1.5 + 0.10 m
# Text columns are built as codes, then taken from these Arrow arrays (no per-case strings).
_TYPES = ("fixed_term", "detention", "surveillance", "life", "death", "exempt")
_TYPE_CODE = {t: i for i, t in enumerate(_TYPES)}


def _string_array(values: tuple[str, ...] | list[str]) -> pa.Array:
    """A small Arrow string array, built from buffers (``pa.array`` would import pandas).

    >>> _string_array(["M", "F"]).to_pylist()
    ['M', 'F']
    """
    data = [v.encode("utf-8") for v in values]
    offsets = np.cumsum([0] + [len(d) for d in data], dtype=np.int32)
    buffers = [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(data))]
    return pa.Array.from_buffers(pa.string(), len(values), buffers, null_count=0)


_TYPE_NAMES = _string_array(_TYPES)
_PROVINCE_NAMES = _string_array([p for p, _ in PROVINCES])
_SEX_NAMES = _string_array(["M", "F"])


# --- The oracle: E[clip(R, a, b)] in closed form ------------------------------------------------
#
# With R = floor(m + e + 0.5), e ~ N(0, s^2) and integers a < b,
#     E[clip(R, a, b)] = E[R] + E[(a - R)+] - E[(R - b)+].
# E[R] = m - E[X - round(X)] and, by the Fourier series of the sawtooth (Poisson summation),
# |E[R] - m| <= (1 / pi) sum_k exp(-2 pi^2 k^2 s^2) / k < 1e-19 for s >= 1.5, so E[R] = m to
# double precision. Each tail is a sum over the integers beyond a boundary,
#     E[(a - R)+] = T(m - a + 0.5, s),  E[(R - b)+] = T(b + 0.5 - m, s),
#     T(c, s) = sum_{i >= 0} Q((c + i) / s),   Q(z) = P(N(0, 1) > z),
# which the Euler-Maclaurin formula gives in closed form: with z = c / s and phi the normal
# density, f(x) = Q((c + x) / s) has f^(2k-1)(0) = -s^(1-2k) He_{2k-2}(z) phi(z), so
#     T = s (phi(z) - z Q(z)) + Q(z) / 2 + phi(z) sum_{k>=1} B_2k / (2k)! s^(1-2k) He_{2k-2}(z)
# (B the Bernoulli numbers, He the probabilists' Hermite polynomials). The k-th term is below
# |B_2k| / (2k)! s^(1-2k) max_z |He_{2k-2}(z) phi(z)|; _EM_TERMS gives, per range of s, the
# number of terms after which every further term is below 1e-16 (17 at s = 1.5, 4 from s = 15).
# The result agrees with the direct sum of up to ~50 normal probabilities (generator version 2
# up to #10) to a few 1e-13 months, which leaves every oracle rounded to 4 decimals unchanged
# (checked on 10 million generated cases; tests/test_generator.py checks it against the
# definition on a grid).
_S_MIN = 1.5  # the closed form needs s >= 1.5; the generator's s = 1.5 + 0.10 m always is
_EM_S_EDGES = np.array([1.75, 2.0, 2.5, 3.0, 4.0, 5.0, 10.0, 15.0])
# the number of terms for s in [1.5, 1.75), [1.75, 2), ..., [10, 15), [15, inf)
_EM_TERMS = np.array([17, 13, 11, 9, 8, 7, 6, 5, 4], np.int8)
_Z_FAR = 9.0  # beyond 9 standard deviations Q is 0 or 1 and phi is 0 to double precision
_SQRT_2PI = math.sqrt(2.0 * math.pi)


def _bernoulli_over_factorial(k_max: int) -> np.ndarray:
    """``B_2k / (2k)!`` for ``k = 1 .. k_max``, from exact rational Bernoulli numbers.

    >>> _bernoulli_over_factorial(2).tolist()  # 1/6 / 2!, -1/30 / 4!
    [0.08333333333333333, -0.001388888888888889]
    """
    from fractions import Fraction

    a: list[Fraction] = []
    b = []
    for j in range(2 * k_max + 1):  # Akiyama-Tanigawa: b[j] = B_j
        a.append(Fraction(1, j + 1))
        for i in range(j, 0, -1):
            a[i - 1] = i * (a[i - 1] - a[i])
        b.append(a[0])
    return np.array([float(b[2 * k] / math.factorial(2 * k)) for k in range(1, k_max + 1)])


_EM_BETA = _bernoulli_over_factorial(int(_EM_TERMS.max()))
# the same, looked up by floor(4 s) (every edge is a multiple of 1/4): one gather, no search
_EM_QUARTERS = int(4 * _EM_S_EDGES[-1]) + 1
_EM_TERMS_BY_QUARTER = _EM_TERMS[
    np.searchsorted(_EM_S_EDGES, np.arange(_EM_QUARTERS) / 4.0, side="right")
]

# Q(z) on [-9, 9] by its Taylor expansion about the nearest point of a grid of step 1/64, with
# the derivatives Q^(n)(z) = (-1)^n He_{n-1}(z) phi(z): the remainder after _Q_ORDER terms is
# below 1e-17 for |h| <= 1/128. The grid values come from math.erfc.
_Q_STEP = 64  # grid points per unit
_Q_ORDER = 6


def _q_taylor_table() -> np.ndarray:
    g = np.arange(-_Z_FAR * _Q_STEP, _Z_FAR * _Q_STEP + 1) / _Q_STEP
    table = np.empty((_Q_ORDER + 1, g.size))
    for col, z in enumerate(g.tolist()):
        phi = math.exp(-0.5 * z * z) / _SQRT_2PI
        table[0, col] = 0.5 * math.erfc(z / math.sqrt(2.0))
        he_prev, he, fact = 0.0, 1.0, 1.0  # He_{n-2}, He_{n-1}, n!
        for n in range(1, _Q_ORDER + 1):
            fact *= n
            table[n, col] = (-1.0) ** n * he * phi / fact
            he_prev, he = he, z * he - (n - 1) * he_prev
    return table


_Q_TABLE = _q_taylor_table()


def _normal_sf(z: np.ndarray) -> np.ndarray:
    """``Q(z) = P(N(0, 1) > z)`` elementwise, to about 2e-16 absolute (0 or 1 beyond 9).

    >>> _normal_sf(np.array([-1.0, 0.0, 1.959963984540054])).round(12).tolist()
    [0.841344746069, 0.5, 0.025]
    """
    z = np.clip(z, -_Z_FAR, _Z_FAR)
    grid = np.rint(z * _Q_STEP)
    h = z - grid / _Q_STEP
    idx = grid.astype(np.intp) + int(_Z_FAR * _Q_STEP)
    acc = _Q_TABLE[_Q_ORDER].take(idx)
    for n in range(_Q_ORDER - 1, -1, -1):
        acc *= h
        acc += _Q_TABLE[n].take(idx)
    return acc


def _tail_sum(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``T(c, s) = sum_{i >= 0} Q((c + i) / s)`` elementwise (see the comment above), s >= 1.5.

    >>> _tail_sum(np.array([-20.5, 40.0]), np.array([2.0, 2.0])).tolist()  # far below, far above
    [21.0, 0.0]
    """
    out = np.zeros_like(c)
    act = np.flatnonzero(c < _Z_FAR * s)  # beyond, every term is 0 to double precision
    if act.size == 0:
        return out
    # the cases by number of terms, most first, so that each term is a prefix of the arrays
    terms = _EM_TERMS_BY_QUARTER[np.minimum(s[act] * 4.0, _EM_QUARTERS - 1).astype(np.intp)]
    order = np.argsort(-terms, kind="stable")  # int8: a radix sort
    act = act[order]
    c, s = c[act], s[act]
    n_at_least = np.cumsum(np.bincount(terms, minlength=_EM_TERMS.max() + 1)[::-1])[::-1]
    z = c / s
    q = _normal_sf(z)
    phi = np.exp(-0.5 * z * z) / _SQRT_2PI
    # term k is B_2k / (2k)! F_{k-1} with F_j = s^-(2j+1) He_2j(z); from
    # He_{2j+2} = (z^2 - 4j - 1) He_2j - 2j (2j - 1) He_{2j-2}, with w = 1 / s^2:
    # F_{j+1} = (w z^2 - (4j + 1) w) F_j - 2j (2j - 1) w^2 F_{j-1}
    w = 1.0 / (s * s)
    w2, w4 = w * w, 4.0 * w
    a = w * (z * z) - w  # w z^2 - (4j + 1) w for j = 0
    f_prev, f = np.zeros_like(z), 1.0 / s  # F_{j-1}, F_j for j = 0
    corr = _EM_BETA[0] * f
    for k in range(2, int(terms[order[0]]) + 1):
        j = k - 2  # F_{j+1} = F_{k-1} from F_j and F_{j-1}
        p = int(n_at_least[k])
        nxt = a[:p] * f[:p]
        if j > 0:
            nxt -= (2 * j * (2 * j - 1)) * w2[:p] * f_prev[:p]
        f_prev, f = f[:p], nxt
        corr[:p] += _EM_BETA[k - 1] * f
        a = a[:p] - w4[:p]
    out[act] = s * (phi - z * q) + 0.5 * q + phi * corr
    return out


def _clip_round_mean_sum(m: np.ndarray, s: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The same mean as a direct sum over the outcomes within 9 s of m (any s > 0; slower)."""
    out = np.array(a, dtype=np.float64)
    j_one = np.clip(np.floor(m - 0.5 - _Z_FAR * s), a, b)
    j_zero = np.clip(np.ceil(m - 0.5 + _Z_FAR * s) + 1, a, b)
    out += j_one - a
    for i in range(int(np.max(j_zero - j_one, initial=0))):
        j = j_one + i
        on = j < j_zero
        out[on] += _normal_sf((j[on] + 0.5 - m[on]) / s[on])  # P(R > j)
    return out


def _clip_round_mean(m: np.ndarray, s: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """E[clip(floor(m + e + 0.5), a, b)], e ~ N(0, s^2), for integer a < b (elementwise).

    In closed form (the comment above), a few dozen array operations per case; elements with
    ``s < 1.5`` (never made by the generator) are summed directly.

    >>> _clip_round_mean(np.array([10.0]), np.array([2.5]), np.array([1.0]), np.array([36.0]))
    array([10.00008813])
    """
    m, s = np.asarray(m, np.float64), np.asarray(s, np.float64)
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    out = m + _tail_sum(m - a + 0.5, s) - _tail_sum(b + 0.5 - m, s)
    small = s < _S_MIN
    if small.any():
        out[small] = _clip_round_mean_sum(m[small], s[small], a[small], b[small])
    return out


def _day_weights() -> tuple[np.ndarray, np.ndarray]:
    days = np.arange(np.datetime64(FIRST_DAY), np.datetime64(LAST_DAY) + 1)
    w = np.ones(days.shape[0])
    weekday = (days.astype(np.int64) + 3) % 7  # 0 = Monday (1970-01-01 was a Thursday)
    w[weekday >= 5] = WEEKEND_WEIGHT
    for sf in SPRING_FESTIVAL:
        start = np.datetime64(sf)
        w[(days >= start) & (days < start + 14)] *= 0.3
    w[(days >= np.datetime64(COVID_STOP[0])) & (days <= np.datetime64(COVID_STOP[1]))] *= (
        COVID_WEIGHT
    )
    return days, w / w.sum()


# Assumed frequencies that depend on the kind only (minor, serious, grave by death, grave by cruel
# means), looked up by kind code: Poisson means of the slight and (outside the minor tier) minor
# injuries, probabilities of a disability grade, a weapon, surrender and compensation.
_BY_KIND_SLIGHT = np.array([0.35, 0.3, 0.3, 0.3])
_BY_KIND_MINOR = np.array([0.15, 0.25, 0.15, 0.15])
_BY_KIND_DISABILITY = np.array([0.02, 0.55, 0.0, 0.0])
_BY_KIND_WEAPON = np.array([0.45, 0.60, 0.70, 0.70])
_BY_KIND_SURRENDER = np.array([0.38, 0.30, 0.25, 0.25])
_BY_KIND_COMPENSATION = np.array([0.55, 0.45, 0.30, 0.30])


_GRADES_MILD = np.array([7, 8, 9, 10])
_GRADES_SEVERE = np.array([1, 2, 3, 4, 5, 6])


_CHOICE_BUCKETS = 1024  # a power of two: floor(u * 1024) is exact


def _choice(rng: np.random.Generator, p: tuple[float, ...] | np.ndarray, n: int) -> np.ndarray:
    """``rng.choice(len(p), size=n, p=p)``, the same draws a few times faster.

    The same inverse-CDF draw as numpy's (one uniform ``u`` a case, normalised cumulative sums
    ``cdf``, the index = the number of ``cdf`` values <= ``u``), counted without a binary search:
    by comparisons for a few categories; else from a table over 1024 equal buckets of ``u``,
    exact in every bucket that holds no ``cdf`` value, searched only in the others.

    >>> a = np.random.default_rng(3).choice(4, size=1000, p=[0.1, 0.2, 0.3, 0.4])
    >>> bool((_choice(np.random.default_rng(3), [0.1, 0.2, 0.3, 0.4], 1000) == a).all())
    True
    >>> p = np.arange(1.0, 32.0) / np.arange(1.0, 32.0).sum()
    >>> a = np.random.default_rng(4).choice(31, size=1000, p=p)
    >>> bool((_choice(np.random.default_rng(4), p, 1000) == a).all())
    True
    """
    cdf = np.asarray(p, np.float64).cumsum()
    cdf /= cdf[-1]
    u = rng.random(n)
    if cdf.size <= 8:
        idx = (u >= cdf[0]).astype(np.int64)
        for c in cdf[1:-1]:  # u < cdf[-1] = 1 always
            idx += u >= c
        return idx
    edges = np.arange(_CHOICE_BUCKETS + 1) / _CHOICE_BUCKETS
    below = np.searchsorted(cdf, edges[:-1], side="right")  # count of cdf <= bucket start
    mixed = np.searchsorted(cdf, edges[1:], side="left") != below  # a cdf value inside
    bucket = (u * _CHOICE_BUCKETS).astype(np.intp)
    idx = below.take(bucket)
    redo = np.flatnonzero(mixed.take(bucket))
    idx[redo] = np.searchsorted(cdf, u[redo], side="right")
    return idx


def _bern(rng: np.random.Generator, p: np.ndarray | float, size: int) -> np.ndarray:
    return rng.random(size) < p


_EPOCH = "1970-01-01"  # date32 counts days from it
_NUMPY_TYPE = {pa.int8(): np.int8, pa.int32(): np.int32, pa.int64(): np.int64,
               pa.float64(): np.float64, pa.date32(): np.int32}  # fmt: skip


def _arrow(x: np.ndarray, typ: pa.DataType, valid: np.ndarray | None = None) -> pa.Array:
    """A numpy column as an Arrow array of ``typ`` over the same memory, ``~valid`` as nulls.

    Built from buffers: ``pa.array`` on a numpy array would import pandas (~0.4 s) and copy.

    >>> _arrow(np.array([1.0, 2.0, 3.0]), pa.float64(), np.array([True, False, True])).to_pylist()
    [1.0, None, 3.0]
    >>> _arrow(np.array([True, False]), pa.bool_()).to_pylist()
    [True, False]
    """
    n = x.shape[0]
    if typ == pa.bool_():
        data = pa.py_buffer(np.packbits(x, bitorder="little"))
    else:
        data = pa.py_buffer(np.ascontiguousarray(x, dtype=_NUMPY_TYPE[typ]))
    if valid is None:
        return pa.Array.from_buffers(typ, n, [None, data], null_count=0)
    bits = pa.py_buffer(np.packbits(valid, bitorder="little"))
    return pa.Array.from_buffers(typ, n, [bits, data], null_count=n - int(np.count_nonzero(valid)))


_ID_PREFIX = "SYN-"
_ID_DIGITS = 9
# "0000" .. "9999" as ASCII bytes, one row each
_FOUR_DIGITS = (np.arange(10_000)[:, None] // np.array([1000, 100, 10, 1]) % 10 + 48).astype(
    np.uint8
)
# one id's bytes: the prefix, then the 9 digits as 1 + 4 + 4 (four bytes copied at a time)
_ID_LAYOUT = np.dtype(
    {
        "names": ["prefix", "d1", "d2_5", "d6_9"],
        "formats": ["S4", "u1", "u4", "u4"],
        "offsets": [0, 4, 5, 9],
        "itemsize": 13,
    }
)


def _case_ids(first: int, n: int) -> pa.Array:
    """``SYN-000000001``-style ids ``first .. first + n - 1``, written digit by digit.

    >>> _case_ids(99, 2).to_pylist()
    ['SYN-000000099', 'SYN-000000100']
    """
    width = len(_ID_PREFIX) + _ID_DIGITS
    if first + n > 10**_ID_DIGITS:  # longer numbers than the padding: the general path
        k = pa.array(list(range(first, first + n)), pa.int64())
        return pc.binary_join_element_wise(
            _ID_PREFIX, pc.utf8_lpad(pc.cast(k, pa.string()), _ID_DIGITS, "0"), ""
        )
    k = np.arange(first, first + n, dtype=np.int64)
    text = np.empty(n, _ID_LAYOUT)
    text["prefix"] = _ID_PREFIX.encode("ascii")
    text["d1"] = _FOUR_DIGITS[k // 10**8, 3]
    text["d2_5"] = _FOUR_DIGITS.view(np.uint32)[(k // 10**4) % 10**4, 0]
    text["d6_9"] = _FOUR_DIGITS.view(np.uint32)[k % 10**4, 0]
    offsets = np.arange(0, width * (n + 1), width, dtype=np.int32)
    return pa.Array.from_buffers(
        pa.string(),
        n,
        [None, pa.py_buffer(offsets), pa.py_buffer(text.view(np.uint8))],
        null_count=0,
    )


def _chunk(rng: np.random.Generator, dates: np.ndarray, first_id: int) -> pa.Table:
    """Generate the cases of one chunk (dates given, sorted)."""
    n = dates.shape[0]
    t = (dates - np.datetime64(FIRST_DAY)).astype(np.float64) / 365.25  # years since 2019
    pop = np.array([p for _, p in PROVINCES])
    prov = _choice(rng, pop / pop.sum(), n)
    kind = _choice(rng, P_TIER, n)  # 0 minor, 1 serious, 2 grave death, 3 grave cruel
    minor_t, serious_t, death_t, cruel_t = (kind == i for i in range(4))

    # victims and disability (assumed frequencies)
    u = rng.random(n)
    v_slight = rng.poisson(_BY_KIND_SLIGHT[kind])
    v_minor = np.where(minor_t, 1 + (u < 0.18) + (u < 0.04), rng.poisson(_BY_KIND_MINOR[kind]))
    v_serious = np.where(serious_t, 1 + (u < 0.08), 0) + np.where(cruel_t, 1, 0)
    v_serious += np.where(death_t, rng.poisson(0.1, n), 0)
    v_dead = np.where(death_t, 1 + (u < 0.05), 0)
    grade = np.zeros(n, dtype=np.int64)  # 0 = none
    g_mild = _GRADES_MILD[_choice(rng, [0.1, 0.2, 0.3, 0.4], n)]
    g_severe = _GRADES_SEVERE[_choice(rng, [0.05, 0.08, 0.12, 0.15, 0.25, 0.35], n)]
    has_dis = _bern(rng, _BY_KIND_DISABILITY[kind], n)
    grade = np.where(has_dis, np.where(minor_t, 10, g_mild), grade)
    grade = np.where(cruel_t, g_severe, grade)
    cruel = (
        cruel_t | (serious_t & _bern(rng, 0.005, n) & (grade > 6)) | (death_t & _bern(rng, 0.03, n))
    )

    # defendant
    ua = rng.random(n)
    adult = np.clip(np.rint(rng.normal(38.0, 11.0, n)), 18, 74)
    young = np.where(minor_t, rng.integers(16, 18, n), rng.integers(14, 18, n))
    old = rng.integers(75, 86, n)
    age = np.where(ua < 0.03, young, np.where(ua < 0.036, old, adult)).astype(np.int64)
    male = _bern(rng, 0.91, n)

    # circumstances (assumed frequencies); plea leniency rises over 2019-2024 (D2)
    grave = death_t | cruel_t
    weapon = _bern(rng, _BY_KIND_WEAPON[kind], n)
    accessory = _bern(rng, 0.08, n)
    attempted = ~minor_t & _bern(rng, 0.01, n)
    surrender = _bern(rng, _BY_KIND_SURRENDER[kind], n)
    p_plea = 0.92 / (1.0 + np.exp(-2.2 * (t - 0.6 - REGION_PLEA_LAG[prov])))
    plea = _bern(rng, p_plea, n)
    confession = ~surrender & (_bern(rng, 0.6, n) | plea)
    court_plea = plea | _bern(rng, 0.9, n)
    compensation = _bern(rng, _BY_KIND_COMPENSATION[kind], n)
    forgiveness = _bern(rng, np.where(compensation, 0.7, 0.06), n)
    reconciliation = minor_t & compensation & forgiveness & _bern(rng, 0.12, n)
    victim_fault = _bern(rng, np.where(grave, 0.18, 0.12), n)
    recidivist = _bern(rng, 0.07, n)
    prior = ~recidivist & _bern(rng, 0.12, n)

    # stage 1 and 2: starting point and baseline (months)
    S = np.array(START_POINT)[kind]
    B = S + 1.5 * v_slight
    B += 4.5 * np.where(minor_t, v_minor - 1, v_minor)
    B += 18.0 * np.where(serious_t | cruel_t, v_serious - 1, v_serious)
    B += 36.0 * np.maximum(v_dead - 1, 0)
    g = np.where(grade == 0, 11, grade)
    B += 2.0 * np.clip(11 - g, 0, 4) + 9.0 * np.clip(7 - g, 0, 6)
    B *= np.where(weapon, 1.10, 1.0)
    # stage 3: multiplicative first, then percentages that add up
    M = np.where(age < 16, 0.55, np.where(age < 18, 0.70, np.where(age >= 75, 0.75, 1.0)))
    M *= np.where(attempted, 0.60, 1.0) * np.where(accessory, 0.65, 1.0)
    comp = np.where(
        compensation & forgiveness,
        0.25,
        np.where(compensation, 0.15, np.where(forgiveness, 0.10, 0.0)),
    )
    comp = np.maximum(comp, np.where(reconciliation, 0.35, 0.0))
    r = 0.25 * surrender + 0.12 * confession + 0.05 * (court_plea & ~plea) + comp
    r += 0.10 * victim_fault + 0.12 * plea
    r = np.minimum(r, 0.60)
    Bm = B * M
    m = Bm * (1.0 - r + 0.05 * prior) + np.where(recidivist, np.maximum(3.0, 0.25 * Bm), 0.0)
    m *= REGION_SEVERITY[prov]

    # noise, rounding, clipping (special mitigation lowers the floor)
    s = NOISE_SD[0] + NOISE_SD[1] * m
    e = rng.normal(0.0, 1.0, n) * s
    ground = surrender | accessory | attempted | (age < 18)
    q = np.where(~minor_t & (r >= 0.30), np.where(ground, P_ART63[0], P_ART63[1]), 0.0)
    art63 = rng.random(n) < q
    L, U = TIER_FLOOR[kind], TIER_CEIL[kind]
    L63 = ART63_FLOOR[kind]
    R = np.floor(m + e + 0.5)
    Y = np.clip(R, np.where(art63, L63, L), U)
    mean = _clip_round_mean(m, s, L, U)
    hit = q > 0  # the lowered floor matters only where special mitigation can happen
    mean[hit] = (1.0 - q[hit]) * mean[hit] + q[hit] * _clip_round_mean(
        m[hit], s[hit], L63[hit], U[hit]
    )

    # outcomes without a month term, independent of e
    p_life = np.where(grave, 0.05 + 0.10 * ((v_dead >= 2) | cruel_t) + 0.05 * recidivist, 0.0)
    p_death = np.where(grave, 0.01 + 0.03 * (v_dead >= 2), 0.0)
    p_exempt = np.where(minor_t, np.where(r >= 0.35, 0.03, 0.003), 0.0)
    uo = rng.random(n)
    life = uo < p_life
    death = ~life & (uo < p_life + p_death)
    exempt = uo < p_exempt
    no_term = life | death | exempt
    kind_s = np.where(Y < 6, _TYPE_CODE["detention"], _TYPE_CODE["fixed_term"])
    kind_s[(Y == 6) & _bern(rng, 0.15, n)] = _TYPE_CODE["detention"]
    kind_s[minor_t & (Y >= 3) & (Y <= 24) & _bern(rng, 0.02, n)] = _TYPE_CODE["surveillance"]
    kind_s[life] = _TYPE_CODE["life"]
    kind_s[death] = _TYPE_CODE["death"]
    kind_s[exempt] = _TYPE_CODE["exempt"]
    p_susp = 0.10 + 0.30 * forgiveness + 0.20 * reconciliation + 0.10 * surrender + 0.10 * plea
    p_susp = np.clip(p_susp - 0.15 * (Y > 24), 0.0, 0.85)
    term_or_detention = (kind_s == _TYPE_CODE["fixed_term"]) | (kind_s == _TYPE_CODE["detention"])
    can = ~no_term & ~recidivist & (Y <= 36) & term_or_detention
    suspended = (can & _bern(rng, p_susp, n)) | (death & _bern(rng, 0.75, n))

    months = np.where(no_term, np.nan, Y)
    oracle = np.where(no_term, np.nan, np.round(mean, 4))
    term = ~no_term
    i64, f64 = pa.int64(), pa.float64()
    cols: dict[str, pa.Array] = {
        "case_id": _case_ids(first_id, n),
        "judgment_date": _arrow((dates - np.datetime64(_EPOCH, "D")).astype(np.int32), pa.date32()),
        "sentence_months": _arrow(months, f64, term),
        "sentence_type": _TYPE_NAMES.take(_arrow(kind_s, i64)),
        "suspended": _arrow(suspended, pa.bool_()),
        "province": _PROVINCE_NAMES.take(_arrow(prov, i64)),
        "victims_slight": _arrow(v_slight, i64),
        "victims_minor": _arrow(v_minor, i64),
        "victims_serious": _arrow(v_serious, i64),
        "victims_dead": _arrow(v_dead, i64),
        "disability_grade": _arrow(grade, i64, grade != 0),
        "defendant_age": _arrow(age, i64),
        "defendant_sex": _SEX_NAMES.take(_arrow(~male, pa.int8())),
        "surrender": _arrow(surrender, pa.bool_()),
        "confession": _arrow(confession, pa.bool_()),
        "court_plea": _arrow(court_plea, pa.bool_()),
        "plea_leniency": _arrow(plea, pa.bool_()),
        "compensation": _arrow(compensation, pa.bool_()),
        "forgiveness": _arrow(forgiveness, pa.bool_()),
        "reconciliation": _arrow(reconciliation, pa.bool_()),
        "victim_fault": _arrow(victim_fault, pa.bool_()),
        "accessory": _arrow(accessory, pa.bool_()),
        "attempted": _arrow(attempted, pa.bool_()),
        "recidivist": _arrow(recidivist, pa.bool_()),
        "prior_record": _arrow(prior, pa.bool_()),
        "weapon": _arrow(weapon, pa.bool_()),
        "cruel_means": _arrow(cruel, pa.bool_()),
        "statutory_min_months": _arrow(L, f64),
        "statutory_max_months": _arrow(U, f64),
        "true_mean_months": _arrow(oracle, f64, term),
    }
    schema = _file_schema()
    return pa.Table.from_arrays([cols[f.name] for f in schema], schema=schema)


def _file_schema() -> pa.Schema:
    """The canonical Arrow schema without ``row``: what the generator writes."""
    full = canonical_arrow_schema()
    return full.remove(full.get_field_index(ROW_COLUMN))


def _default_threads() -> int:
    """Worker threads for :func:`generate`: the CPUs this process may use, at most 4."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(4, cpus))


def generate(
    n: int, seed: int = 0, chunk_size: int = CHUNK, *, threads: int | None = None
) -> Iterator[pa.Table]:
    """Yield the ``n`` synthetic cases of ``seed`` in replay order, ``chunk_size`` at a time.

    Tables have the canonical columns (without ``row``). The output depends on ``chunk_size``
    (:func:`write_sample` always uses :data:`CHUNK`) but not on ``threads``: each chunk has its
    own random stream, so chunks are generated side by side in ``threads`` worker threads
    (default: the usable CPUs, at most 4; numpy and Arrow release the GIL) and yielded in order.
    Memory is bounded by ``chunk_size`` times (``threads`` + 2).
    """
    if n < 1:
        raise DataError(f"--n must be at least 1, got {n}")
    if seed < 0:
        raise DataError(f"--seed must be >= 0, got {seed}")
    days, w = _day_weights()
    ends = np.cumsum(np.random.default_rng([seed, 0]).multinomial(n, w))

    def make(c: int) -> pa.Table:
        start = c * chunk_size
        stop = min(start + chunk_size, n)
        dates = days[np.searchsorted(ends, np.arange(start, stop), side="right")]
        return _chunk(np.random.default_rng([seed, 1 + c]), dates, start + 1)

    n_chunks = -(-n // chunk_size)
    workers = min(n_chunks, threads if threads is not None else _default_threads())
    if workers <= 1:
        for c in range(n_chunks):
            yield make(c)
        return
    from collections import deque
    from concurrent.futures import Future, ThreadPoolExecutor

    with ThreadPoolExecutor(workers, thread_name_prefix="sentencing-sample") as pool:
        pending: deque[Future[pa.Table]] = deque()
        try:
            for c in range(n_chunks):
                pending.append(pool.submit(make, c))
                if len(pending) > workers:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:  # closed early or failed: drop what has not started
            for future in pending:
                future.cancel()


# Arrow scalars for the CSV cells, made without pandas (a Python str or float as a compute
# argument would import it)
_TEXT = {v: _string_array([v])[0] for v in ("true", "false", ".", "")}
_F64_ZERO = _arrow(np.zeros(1), pa.float64())[0]


def _csv_strings(table: pa.Table) -> pa.Table:
    """Every column as fixed-format strings (platform independent), nulls as empty cells.

    Integers and whole months in decimal, ``true_mean_months`` with exactly 4 decimals, booleans
    ``true|false``, dates ISO ``YYYY-MM-DD``.
    """
    cols: list[pa.Array] = []
    for name in table.column_names:
        col = table.column(name).combine_chunks()
        typ = col.type
        if pa.types.is_boolean(typ):
            v = pc.if_else(col, _TEXT["true"], _TEXT["false"])
        elif pa.types.is_floating(typ) and name == "true_mean_months":
            # x is already rounded to 4 decimals: print k / 10^4 with k = rint(x 10^4)
            filled = col.fill_null(_F64_ZERO)  # to numpy from the buffer: to_numpy imports pandas
            x = np.frombuffer(filled.buffers()[1], np.float64, len(filled), 8 * filled.offset)
            k = np.rint(x * 10_000).astype(np.int64)
            whole = pc.cast(_arrow(k // 10_000, pa.int64()), pa.string())
            frac = pc.utf8_lpad(pc.cast(_arrow(k % 10_000, pa.int64()), pa.string()), 4, "0")
            v = pc.binary_join_element_wise(whole, frac, _TEXT["."])
        elif pa.types.is_floating(typ):  # whole months and bounds
            v = pc.cast(pc.cast(col.fill_null(_F64_ZERO), pa.int64()), pa.string())
        else:
            v = pc.cast(col, pa.string())
        cols.append(pc.if_else(col.is_valid(), v, _TEXT[""]))
    return pa.Table.from_arrays(cols, names=table.column_names)


@dataclass(frozen=True)
class SampleResult:
    """What :func:`write_sample` wrote."""

    path: Path
    n_rows: int
    sha256: str
    seconds: float


def write_sample(
    out: str | Path, n: int, seed: int = 0, *, force: bool = False, chunk_size: int = CHUNK
) -> SampleResult:
    """Generate ``n`` cases and write them to ``out`` (``.csv`` or ``.parquet``) atomically.

    Raises :class:`OutputExistsError` if ``out`` exists and ``force`` is false.
    """
    from sentencing_cli.data.sniff import scan_bytes

    t0 = time.perf_counter()
    path = Path(out)
    fmt = detect_format(path)
    if fmt == "jsonl":
        raise DataError(f"{path}: sample writes .csv or .parquet, not JSON Lines")
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: already exists; pass --force to overwrite it")
    if n < 1:
        raise DataError(f"--n must be at least 1, got {n}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        if fmt == "csv":
            names = [f.name for f in _file_schema()]
            string_schema = pa.schema([pa.field(c, pa.string()) for c in names])
            # no quoting: generated cells never hold commas, quotes or line breaks (pyarrow
            # refuses to write such a cell unquoted rather than corrupt the file)
            options = pacsv.WriteOptions(include_header=False, quoting_style="none")
            with tmp.open("wb") as fh:
                fh.write((",".join(names) + "\n").encode("utf-8"))
                with pacsv.CSVWriter(fh, string_schema, write_options=options) as writer:
                    for table in generate(n, seed, chunk_size):
                        writer.write_table(_csv_strings(table))
        else:
            with pq.ParquetWriter(
                tmp,
                _file_schema(),
                compression="zstd",
                compression_level=3,
                use_dictionary=True,
                write_statistics=True,
                version="2.6",
                store_schema=True,
            ) as writer:
                for table in generate(n, seed, chunk_size):
                    writer.write_table(table, row_group_size=chunk_size)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return SampleResult(path, n, scan_bytes(path), time.perf_counter() - t0)
