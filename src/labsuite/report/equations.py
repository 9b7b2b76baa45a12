"""The equations the report typesets itself (LaTeX, rendered by :mod:`labsuite.report.mathhtml`).

Each block is shown where its chapter starts: the Twin Rotor model (guide §2, eqs. 27-32, 37, 38, 42, 43, and the
operating-point condition), the designs of §3.2 (linearization, LQR cost and Riccati equation, Kalman filter and its
Riccati equation, LQG), and the paper's stability LMI (eqs. 6-8, 10, 20). The numbers ``(k)`` are the documents'
equation numbers. The captions are catalog keys ``eq.<block>.<name>`` (both languages); the LaTeX is
language-independent and lives only here. The symbolic A, B entries are not here: they are computed
(:func:`labsuite.control.design.structured.structured_linearization`) and shown in their experiment's tables.
"""

from __future__ import annotations

__all__ = ["EQUATIONS", "BLOCK_OF_CHAPTER"]

#: block -> [(name, LaTeX, equation label)]
EQUATIONS: dict[str, list[tuple[str, str, str]]] = {
    "twin_model": [
        ("state", r"x = \begin{bmatrix} \varphi & \dot\varphi & \theta & \dot\theta & \omega_\varphi & \omega_\theta "
                  r"& i_\varphi & i_\theta \end{bmatrix}^\top, \quad u = \begin{bmatrix} v_\theta & v_\varphi "
                  r"\end{bmatrix}^\top, \quad y = \begin{bmatrix} \varphi & \theta \end{bmatrix}^\top", ""),
        ("thrust", r"F_\varphi = K_\varphi \, \operatorname{sign}(\omega_\varphi) \, \omega_\varphi^2, \quad "
                   r"F_\theta = K_\theta \, \operatorname{sign}(\omega_\theta) \, \omega_\theta^2", "(27, 28)"),
        ("motor", r"J_{m,\varphi} \dot\omega_\varphi = G_\varphi i_\varphi - B_\varphi \omega_\varphi, \quad "
                  r"J_{m,\theta} \dot\omega_\theta = G_\theta i_\theta - B_\theta \omega_\theta", "(29, 30)"),
        ("armature", r"v_\varphi = L_{a,\varphi} \frac{d i_\varphi}{dt} + R_{a,\varphi} i_\varphi + G_\varphi "
                     r"\omega_\varphi, \quad v_\theta = L_{a,\theta} \frac{d i_\theta}{dt} + R_{a,\theta} i_\theta "
                     r"+ G_\theta \omega_\theta", "(31, 32)"),
        ("torque_y", r"I_{yy} \ddot\varphi - I_{yz} \ddot\theta - I_{zx} \dot\theta^2 = T_g(\varphi) - "
                     r"\varsigma_\varphi \dot\varphi + L_e F_\varphi", "(37, 42)"),
        ("torque_z", r"I_{zz} \ddot\theta + 2 I_{zx} \dot\varphi \dot\theta + I_{xy} \dot\varphi^2 - I_{yz} "
                     r"\ddot\varphi = - \varsigma_\theta \dot\theta - d \, F_\varphi \sin\varphi + L_t F_\theta",
         "(38, 43)"),
        ("inertia", r"\begin{bmatrix} I_{yy} & -I_{yz} \\ -I_{yz} & I_{zz} \end{bmatrix} \begin{bmatrix} "
                    r"\ddot\varphi \\ \ddot\theta \end{bmatrix} = \begin{bmatrix} \sum T_y + I_{zx} \dot\theta^2 \\ "
                    r"\sum T_z - 2 I_{zx} \dot\varphi \dot\theta - I_{xy} \dot\varphi^2 \end{bmatrix}, \quad "
                    r"\det J = I_{yy} I_{zz} - I_{yz}^2", ""),
        ("operating_point", r"f(x_0, u_0) = 0 \quad \text{with} \quad \varphi = \varphi_0, \; \theta = \theta_0, "
                            r"\; \dot\varphi = \dot\theta = 0", ""),
        ("linearization", r"\Delta \dot x = A \, \Delta x + B \, \Delta u + G \, \Delta w, \quad \Delta y = C \, "
                          r"\Delta x + \Delta v, \quad A = \frac{\partial f}{\partial x}(x_0, u_0), \; "
                          r"B = \frac{\partial f}{\partial u}(x_0, u_0)", "(4)"),
    ],
    "design": [
        ("cost", r"J = \int_0^{t_f} \left( \Delta x^\top Q \, \Delta x + \Delta u^\top R \, \Delta u \right) dt",
         "(20)"),
        ("riccati", r"A^\top P + P A - P B R^{-1} B^\top P + Q = 0, \quad K = R^{-1} B^\top P", "(21, 23)"),
        ("law", r"u(t) = u_0 - K \left( x(t) - x_0 \right)", "(17)"),
        ("noise", r"w \sim N(0, W), \quad v \sim N(0, V)", ""),
        ("kalman", r"A P_e + P_e A^\top - P_e C^\top V^{-1} C P_e + G W G^\top = 0, \quad L = P_e C^\top V^{-1}",
         "(13, 15)"),
        ("observer", r"\Delta \dot{\hat x} = A \, \Delta \hat x + B \, \Delta u + L \left( \Delta y - C \, \Delta "
                     r"\hat x \right), \quad \dot e = (A - L C) \, e", "(10, 11)"),
        ("lqg", r"u(t) = u_0 - K \left( \hat x(t) - x_0 \right)", ""),
    ],
    "paper_lmi": [
        ("system", r"\dot z(t) = \left( \hat A + \hat B K_{pi} \right) z(t) + \hat B K_{pi_h} z(t - h) + "
                   r"\hat\eta(t), \quad \hat A = \begin{bmatrix} A & 0 \\ C & 0 \end{bmatrix}, \; \hat B = "
                   r"\begin{bmatrix} B \\ 0 \end{bmatrix}", "(6)"),
        ("lmi", r"\mathcal{M}(Q_0, Q_1) + 2 \sigma \mathcal{N}(Q_0) \prec 0", "(20)"),
        ("blocks", r"\mathcal{M} = \begin{bmatrix} \hat A Q_0 + \hat B Y_0 + Q_0 \hat A^\top + Y_0^\top \hat B^\top "
                   r"+ Q_1 & \hat B Y_1 \\ Y_1^\top \hat B^\top & - e^{-2 \sigma h} Q_1 \end{bmatrix}, \quad "
                   r"\mathcal{N} = \begin{bmatrix} Q_0 & 0 \\ 0 & 0 \end{bmatrix}", "(10)"),
        ("bound", r"\mu > \frac{\gamma \, \lambda_{max}(Q_0^{-1})}{\sigma \, \lambda_{min}(Q_0^{-1})}", "(8)"),
    ],
}

#: chapter key -> the equation block shown at its start
BLOCK_OF_CHAPTER = {"model": "twin_model", "simulation": "design", "paper": "paper_lmi"}
