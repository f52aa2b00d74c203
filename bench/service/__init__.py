"""`bench serve`: the bench as a service on the bench host (docs/service.md).

``store`` keeps the jobs (SQLite), ``rights`` says who may do what, ``jobs`` turns a job into the
`bench up` it runs, ``server`` answers the requests and schedules, ``client`` is the users' side
(`bench submit | jobs | result | cancel | arm JOB`).
"""
