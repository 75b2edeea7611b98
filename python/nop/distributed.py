"""`nop.distributed`, the documented path of `nop.dataset.distributed` (the Ray backend of `nop.rollouts`)."""

from nop.dataset.distributed import RETRIES as RETRIES
from nop.dataset.distributed import RayRun as RayRun
from nop.dataset.distributed import generate_range as generate_range
from nop.dataset.distributed import generate_system_range as generate_system_range
from nop.dataset.distributed import ray_rollouts as ray_rollouts
