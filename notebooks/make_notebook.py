"""Writes paper_reproduction.ipynb (run: python notebooks/make_notebook.py). Edit cells here."""

from pathlib import Path

import nbformat as nbf

cells = []
md = lambda text: cells.append(nbf.v4.new_markdown_cell(text))  # noqa: E731
code = lambda text: cells.append(nbf.v4.new_code_cell(text))  # noqa: E731

md("""# PSO for robotic swarms — a walk through the paper with `swarm_env`

Rossides, Metcalfe & Hunter (2021) adapt particle swarm optimization so that its velocity
update can drive real robots: every term is bounded with sgn (eq. 13), the controller period
Δt enters the position update (eq. 12), and the parameters follow from the robot's desired
maximum speed and acceleration (Section 3.5). This notebook shows the theory with
`swarm_env.tuning`, renders an episode of the Dynamic Velocity Control (DVC) baseline, and runs
a small version of the paper's evaluation (Figures 5 and 6).""")

code("""import os

import matplotlib.pyplot as plt
import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
# the evaluation below: the paper uses 100 repeats of 750 steps; CI runs a tiny version
REPEATS = int(os.environ.get("SWARM_NB_REPEATS", "10"))
STEPS = int(os.environ.get("SWARM_NB_STEPS", "750"))
WORKERS = int(os.environ.get("SWARM_NB_WORKERS", "0"))""")

md("""## 1. Stability regions (Figure 1)
Classic PSO is order-1 stable for −1 < ω < 1 and 0 < ĉ < 4(ω + 1) (eq. 6) and order-2 stable
below 24(1 − ω²)/(7 − 5ω) (eq. 8). The adapted update only needs 0 ≤ ω < 1 and ĉ > 0 (eq. 16).""")

code("""from swarm_env import tuning

omega = np.linspace(-1, 1, 401)
fig, ax = plt.subplots(figsize=(6, 4))
ax.fill_between(omega, 0, tuning.order1_boundary(omega), alpha=0.25, label="order-1 (eq. 6)")
ax.fill_between(omega, 0, tuning.order2_boundary(omega), alpha=0.45, label="order-2 (eq. 8)")
ax.axvspan(0, 1, color="green", alpha=0.08, label="adapted PSO: 0 ≤ ω < 1, ĉ > 0 (eq. 16)")
ax.plot(0.1, 1.7183, "k*", ms=12, label="Table 1: ω = 0.1, ĉ = 1.7183")
ax.set(xlabel="ω", ylabel="ĉ = c1 + c2", xlim=(-1, 1), ylim=(0, 8.2))
ax.legend(fontsize=8)
assert tuning.order2_stable(0.1, 1.7183) and tuning.adapted_stable(0.1, 1.7183)""")

md("""## 2. Velocity–acceleration state space (Section 3.3, Figure 3)
For ω = 0.6, ĉ = 4, Δt = 1: from any state the deterministic part M̂ẑ lands on the line
a₁ = (ω − 1)u/(ωΔt) (eq. 23), and the random part moves it along slope 1/Δt between a₂ and a₃
(eq. 24). The reachable states from |u| ≤ U_j form a parallelogram; its corners give
U_j = ĉ/(1 − ω) = 10 (eq. 25), A+_j = ĉ/Δt = 4 (eq. 26) and A−_j = −2ĉ/Δt = −8 (the
corrected eq. 27, from Appendix A).""")

code("""w, c, dt = 0.6, 4.0, 1.0
Uj = tuning.max_speed_component(w, c)
Ap = tuning.max_accel_component(c, dt)
Am = tuning.max_decel_component(w, c, dt)
print(f"U_j = {Uj:g} m/s, A+_j = {Ap:g} m/s², A-_j = -{Am:g} m/s²")
assert (Uj, Ap, Am) == (10.0, 4.0, 8.0)

u = np.linspace(-Uj, Uj, 201)
a1 = lambda v: (w - 1) / (w * dt) * v  # noqa: E731
fig, ax = plt.subplots(figsize=(6, 4.5))
corners = []
for uk, b in ((-Uj, -c), (-Uj, c), (Uj, c), (Uj, -c)):
    nxt = w * uk + b
    corners.append((nxt, (nxt - uk) / dt))
ax.fill(*zip(*corners, strict=True), alpha=0.3, color="green", label="reachable z[k+1]")
ax.plot(u, a1(u), "k-", label="a₁ (eq. 23)")
ax.plot(u, a1(u - c) + c / dt, "b--", label="a₂ (eq. 24)")
ax.plot(u, a1(u + c) - c / dt, "r--", label="a₃ (eq. 24)")
ax.plot([Uj, -Uj], [0, 0], "k*", ms=12, label="±U_j")
ax.plot([c], [Ap], "kD", label="A+_j")
ax.plot([w * Uj - c], [-Am], "ks", label="A−_j")
ax.set(xlabel="u (m/s)", ylabel="a (m/s²)", ylim=(-12, 12))
ax.legend(fontsize=8)""")

md("""## 3. Table 1 from the guideline
U = 2.7 m/s (0.9 × the robot's 3 m/s), β = 0.9, Δt = 1 s, d = 2. The cases are named by
ρ = c3/(c1 + c2): the paper's printed row labels are swapped (the row printed "c3 ≪ c1 + c2"
holds ρ = 2).""")

code("""for rho in (2.0, 1.0, 0.5):
    t = tuning.rpso_tuning(2.7, 0.9, 1.0, rho)
    c1, c2, c3 = t.coefficients
    print(f"rho={rho:<4} omega={t.omega:.1f} c_hat={t.c_hat:.4f} c1=c2={c1:.4f} c3={c3:.4f} "
          f"U={t.U:.2f} A+={t.accel_max:.2f} |A-|={t.decel_max:.2f}")""")

md("""## 4. One episode of adapted RPSO + DVC
Each robot re-tunes ω, c1, c2, c3 every step from its two nearest sector readings (Section 4.1),
so it slows down near obstacles and other robots.""")

code("""import swarm_env
from baselines.cases import make_policy
from swarm_env.policy import act

env = swarm_env.parallel_env(dynamics="ideal", render_mode="rgb_array", show_sectors=True,
                             max_steps=STEPS)
policy = make_policy("adapted_rpso_dvc", env)
obs, _ = env.reset(seed=0)
policy.reset(seed=0)
snapshots = {}
while env.agents:
    obs, *_ = env.step(act(policy, obs, list(env.agents)))
    if env.step_count in (STEPS // 3, STEPS):
        snapshots[env.step_count] = env.render()
print(env.swarm_metrics())
fig, axes = plt.subplots(len(snapshots), 1, figsize=(10, 3.5 * len(snapshots)))
for ax, (k, frame) in zip(np.atleast_1d(axes), snapshots.items(), strict=False):
    ax.imshow(frame)
    ax.set_title(f"step {k}")
    ax.axis("off")
env.close()""")

md("""## 5. A small evaluation (Figures 5 and 6)
The seven cases of Table 1 on the same seeds. `make reproduce` runs the full 100 repeats in
both dynamics modes and on the tuned and force-driven robot models (six modes); here `REPEATS`
episodes of `STEPS` steps in the ideal mode.""")

code("""from IPython.display import Image, Markdown, display

from baselines.cases import TABLE1_CASES
from baselines.claims import claims_markdown
from baselines.evaluate import EvalConfig, evaluate
from baselines.plots import plot_collisions, plot_fitness

cfg = EvalConfig(cases=TABLE1_CASES, repeats=REPEATS, workers=WORKERS,
                 env={"dynamics": "ideal", "max_steps": STEPS})
summary = evaluate(cfg, progress=False)
display(Markdown(claims_markdown(summary)))
out = __import__("pathlib").Path("notebook_figures")
out.mkdir(exist_ok=True)
display(Image(str(plot_fitness(summary, out / "fitness.png"))))
display(Image(str(plot_collisions(summary, out / "collisions.png"))))""")

for k, cell in enumerate(cells):  # fixed ids: regenerating changes only the edited cells
    cell.id = f"cell-{k:02d}"
nb = nbf.v4.new_notebook(cells=cells, metadata={
    "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}})
Path(__file__).with_name("paper_reproduction.ipynb").write_text(nbf.writes(nb))
print("wrote notebooks/paper_reproduction.ipynb")
