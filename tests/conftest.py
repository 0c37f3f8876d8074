"""Suite-wide settings: flight-log records are checked strictly against gcs.fly.schema when written."""

import os

os.environ.setdefault("GCS_LOG_STRICT", "1")
