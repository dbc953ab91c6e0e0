"""stctv-bullet: sliding-mode traction control (STCTV) of a tracked vehicle on frozen snow.

One closed loop (:mod:`stctv_bullet.loop`) drives either the paper's two-state model
(:mod:`stctv_bullet.plants.analytic`) or a PyBullet multibody (:mod:`stctv_bullet.plants.bullet`)
through simulated sensors (:mod:`stctv_bullet.sensors`) and the STCTV controller
(:mod:`stctv_bullet.controller`). The snow physics is in :mod:`stctv_bullet.terrain`, every
parameter in :mod:`stctv_bullet.params`.
"""

__version__ = "0.1.0"
