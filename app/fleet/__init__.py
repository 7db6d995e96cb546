"""The command post's view of a battery: every vehicle's satcompass through an MQTT broker.

- :mod:`app.fleet.state`   pure: topic + payload in, per-vehicle view out (who is offline since
                           when, what each one's heading, mode, reason and alarms are)
- :mod:`app.fleet.history` the fleet instance's own SQLite of every event (corrections, alarms,
                           actions), one row per (vehicle, seq): duplicates fall away
- :mod:`app.fleet.service` the subscriber (aiomqtt, a persistent session, reconnecting) feeding
                           both, and the FastAPI app of ``satcompass fleet`` (read-only page, the
                           vehicle console's sign-in, palettes and look)

What each vehicle publishes is app/outputs/mqtt.py; the topics and payloads are docs/fleet.md.
"""
