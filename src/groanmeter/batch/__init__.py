"""Test campaigns at scale: one job description, several executors, one crash-safe store.

    paths --discover--> BatchJob(settings, analyze) --tasks--> RecordingTask...
      --executor (serial | local processes | Dask)--> TaskOutcome...
      --parent: store.write_part (atomic per recording)--> campaign.h5.parts/
      --store.write (atomic rebuild)--> campaign.h5 --stats/report/gate--> summary, HTML

Heavy modules (analysis, Dask) are imported only where they are used.
"""

from groanmeter.batch.executors import (
    DaskExecutor,
    Executor,
    ProcessExecutor,
    SerialExecutor,
    make_executor,
)
from groanmeter.batch.gate import Condition, Gate, Violation
from groanmeter.batch.job import (
    AnalysisSettings,
    BatchJob,
    RecordingResult,
    RecordingTask,
    TaskOutcome,
    discover,
    run_task,
)
from groanmeter.batch.run import BatchRun, run_batch
from groanmeter.batch.stats import CampaignStats, campaign_stats, event_rows
from groanmeter.batch.store import Campaign, CampaignStore, StoredRecording, open_campaign

__all__ = [
    "AnalysisSettings",
    "BatchJob",
    "BatchRun",
    "Campaign",
    "CampaignStats",
    "CampaignStore",
    "Condition",
    "DaskExecutor",
    "Executor",
    "Gate",
    "ProcessExecutor",
    "RecordingResult",
    "RecordingTask",
    "SerialExecutor",
    "StoredRecording",
    "TaskOutcome",
    "Violation",
    "campaign_stats",
    "discover",
    "event_rows",
    "make_executor",
    "open_campaign",
    "run_batch",
    "run_task",
]
