"""Policies: plug-ins that listen to simulation events and decide (DESIGN.md section 4).

Feedback controllers (CRH), open-loop plans (PSH, parametric trajectories), estimators (IPA) and
the TPBVP solver arrive in later issues; they will register by name through the ``edmas.policies``
entry-point group.
"""
