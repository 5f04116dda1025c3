"""
Exact chain counts modulo several primes, for Stage 1's count of valid chains (aleph).

The number of valid chains exceeds 2^64, so the DP carries it modulo primes small enough that
numpy's float64 matrix products stay exact, and recombines the residues with the Chinese
remainder theorem into an exact Python int.
"""

import math

import numpy as np


def _is_prime(n):
    """Deterministic Miller-Rabin for n < 3.3e24."""
    if n < 2:
        return False
    small = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37)
    for p in small:
        if n % p == 0:
            return n == p
    d, s = n - 1, 0
    while d % 2 == 0:
        d //= 2
        s += 1
    for a in small:
        x = pow(a, d, n)
        if x in (1, n - 1):
            continue
        for _ in range(s - 1):
            x = x * x % n
            if x == n - 1:
                break
        else:
            return False
    return True


def _primes_below(limit, count):
    """Return the `count` largest primes below limit."""
    out = []
    n = limit - 1
    while len(out) < count:
        if _is_prime(n):
            out.append(n)
        n -= 1
    return out


def modulus_set(layer_sizes):
    """
    Primes whose product exceeds the number of all chains prod Q_k.

    A sum of at most max(Q) residues below p must stay below 2^52 so that float64 matrix
    products are exact.
    """
    qmax = max(max(layer_sizes), 2)
    limit = 2 ** 52 // qmax
    bits = sum(math.log2(max(q, 1)) for q in layer_sizes) + 1.0
    count = int(bits // math.log2(limit / 2)) + 1
    return np.array(_primes_below(limit, count), dtype=float)


def crt(residues, moduli):
    """Chinese remainder theorem: the unique x < prod(moduli) with x = r_i mod m_i."""
    x, m = 0, 1
    for r, p in zip(residues, moduli):
        r, p = int(r), int(p)
        t = ((r - x) * pow(m, -1, p)) % p
        x += m * t
        m *= p
    return x
