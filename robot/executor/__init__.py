"""Action-chunk executor: merges latency-aligned chunks and streams jerk-limited, safe joint commands."""
from robot.executor.config import ArmLimits, ExecutorConfig
from robot.executor.executor import ChunkExecutor
from robot.executor.validate import ChunkRejected

__all__ = ["ArmLimits", "ChunkExecutor", "ChunkRejected", "ExecutorConfig"]
