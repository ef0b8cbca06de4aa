"""Settings, database, queue, security and error handling shared by the API and the worker."""
