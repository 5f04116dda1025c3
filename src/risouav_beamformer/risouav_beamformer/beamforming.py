"""RIS phase shifts of eq. (17) for a uniform linear array of M elements."""

import numpy as np

TWO_PI = 2.0 * np.pi


def phase_shifts(num_elements, element_spacing, wavelength, phi_bsru, phi_rumt, varpi=0.0):
    """
    Phase shifts vartheta_m, eq. (17), wrapped to [0, 2 pi).

    vartheta_m = 2 pi d (m - 1) / lambda * (phi_BSRU - phi_RUMT) + varpi, m = 1..M, which
    cancels the steering phases of (6) and (7) so that the M reflected paths add coherently.
    """
    m = np.arange(num_elements, dtype=float)
    theta = TWO_PI * element_spacing * m / wavelength * (phi_bsru - phi_rumt) + varpi
    return np.mod(theta, TWO_PI)
