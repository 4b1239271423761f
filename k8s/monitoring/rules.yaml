# Prometheus alerting and recording rules for crease (plain rule-file format: load with
# `rule_files:`, or paste the groups into a PrometheusRule object). Checked offline by
# `promtool check rules` in `make deploy-check`; tests/monitoring.rs checks that every
# metric named here is one /metrics exposes.
groups:
  - name: crease.recording
    rules:
      - record: crease:queue_saturation:ratio
        expr: sum(crease_queue_depth) / clamp_min(sum(crease_queue_capacity), 1)
      - record: crease:workers_busy:ratio
        expr: sum(crease_workers_busy) / clamp_min(sum(crease_workers), 1)
      - record: crease:jobs_failed:ratio_rate15m
        expr: |
          sum(rate(crease_jobs_finished_total{state="failed"}[15m]))
            / clamp_min(sum(rate(crease_jobs_finished_total[15m])), 1e-9)
      - record: crease:points_per_second:rate5m
        expr: sum(rate(crease_points_processed_total[5m]))

  - name: crease.alerts
    rules:
      - alert: CreaseQueueSaturated
        expr: crease:queue_saturation:ratio > 0.9
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "crease job queue over 90% full for 10 minutes"
          description: >-
            {{ $value | humanizePercentage }} of the queue capacity is in use; uploads
            will soon get 429. Add workers or replicas, or raise --queue-capacity.

      - alert: CreaseJobsFailing
        expr: crease:jobs_failed:ratio_rate15m > 0.2 and sum(rate(crease_jobs_finished_total[15m])) > 0
        for: 15m
        labels:
          severity: warning
        annotations:
          summary: "more than 20% of crease jobs fail"
          description: >-
            {{ $value | humanizePercentage }} of the jobs that ended in the last 15 minutes
            failed; read the jobs' error codes (GET /v1/jobs?state=failed).

      - alert: CreaseNoWorkerProgress
        expr: |
          sum(crease_queue_depth) > 0
            and sum(increase(crease_jobs_finished_total[15m])) == 0
        for: 15m
        labels:
          severity: critical
        annotations:
          summary: "crease has queued jobs but finished none in 15 minutes"
          description: >-
            Jobs are waiting and no job has ended for 15 minutes: workers are stuck or
            every job runs into --job-timeout. Check crease_workers_busy and the logs.

      - alert: CreaseHttpErrors
        expr: |
          sum(rate(crease_http_requests_total{status=~"5.."}[5m]))
            / clamp_min(sum(rate(crease_http_requests_total[5m])), 1e-9) > 0.05
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "over 5% of crease HTTP requests answer 5xx"
          description: "{{ $value | humanizePercentage }} of requests fail on the server side."

      - alert: CreaseDown
        expr: absent(up{job="crease"} == 1)
        for: 5m
        labels:
          severity: critical
        annotations:
          summary: "no crease replica is being scraped"
          description: "Prometheus has no healthy crease target (job=\"crease\")."
