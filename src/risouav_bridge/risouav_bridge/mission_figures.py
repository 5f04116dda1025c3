"""The paper's Fig. 6(d) and Fig. 7(b) drawn from a flown mission (planned vs flown path)."""

import os

import numpy as np


def draw_mission_figures(scenario, rows, tube, slot_snr, out):
    """
    Write DIR/fig6d.png (planned setpoints and tube vs the flown path) and DIR/fig7b.png.

    rows: the 10 Hz samples of the flight (dicts with x, y, z, setpoint_*, mt_x, mt_y,
    snr_db); tube: the TubePath message flown (or None); slot_snr: per-slot minimum SNR.
    Returns the file names written.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from risouav_planner.figures import draw_map
    flown = np.array([[r['x'], r['y'], r['z']] for r in rows])
    planned = np.array([[r['setpoint_x'], r['setpoint_y'], r['setpoint_z']] for r in rows])
    mt = np.array([[r['mt_x'], r['mt_y']] for r in rows])
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(111, projection='3d')
    draw_map(ax, scenario, 'Fig. 6(d): planned (green) and flown (blue) RISoUAV path')
    if tube is not None and tube.spheres:
        c = np.array([[s.center.x, s.center.y, s.center.z] for s in tube.spheres])
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=60, facecolors='none', edgecolors='g')
    ok = np.isfinite(planned).all(axis=1)
    ax.plot(planned[ok, 0], planned[ok, 1], planned[ok, 2], color='limegreen', lw=1.2,
            label='planned setpoints')
    ax.plot(flown[:, 0], flown[:, 1], flown[:, 2], color='b', lw=1.0, label='flown')
    ax.plot(mt[:, 0], mt[:, 1], np.full(len(mt), scenario.mt_height), color='m', lw=1.0,
            label='ambulance')
    ax.legend(loc='upper left', fontsize=8)
    fig.tight_layout()
    fig6 = os.path.join(out, 'fig6d.png')
    fig.savefig(fig6, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    if slot_snr:
        x = np.arange(1, len(slot_snr) + 1)
        ax.bar(x, [s['snr_db_min'] for s in slot_snr], color=['tab:blue' if s['los'] else
                                                              'tab:red' for s in slot_snr])
    ax.axhline(scenario.channel.snr_min_db, color='k', ls='--', lw=1, label='SNR_min')
    ax.set_xlabel('trajectory slot')
    ax.set_ylabel('SNR (dB), flown, minimum in slot')
    ax.set_title('Fig. 7(b): SNR per slot of the flown trajectory (red: LoS lost in slot)',
                 fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig7 = os.path.join(out, 'fig7b.png')
    fig.savefig(fig7, dpi=110)
    plt.close(fig)
    return ['fig6d.png', 'fig7b.png']
