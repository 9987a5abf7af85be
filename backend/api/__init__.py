"""HTTP layer: dependencies and one router per resource."""

#: where the API's routes are mounted (the app, the audit's route names, the metrics)
API_PREFIX = "/api/v1"
