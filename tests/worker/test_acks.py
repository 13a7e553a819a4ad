"""Letting go of a lost broker connection (`worker.celery_app`), on real Redis through kombu.

Acknowledging a finished stage (`StageRequest`): on a live channel the message leaves Redis's
unacknowledged hash; on the channel of a connection that has been closed since (a broker
reconnect during the stage) nothing is sent on the dead channel and the request counts as
settled. Closing the lost connection (`StageConsumer`) goes on past kombu's AttributeError,
which stopped the worker."""

from __future__ import annotations

import uuid

import pytest
import redis
from kombu import Connection, Queue

from tests.worker.conftest import REDIS_HOST_URL, _pick_redis_db
from worker.celery_app import StageRequest, channel_is_gone


@pytest.fixture
def broker_url() -> str:
    return f"{REDIS_HOST_URL}/{_pick_redis_db()}"


def _received(broker_url: str):
    """(connection, message): one message taken, unacknowledged, from a fresh queue."""
    queue = Queue(f"s2m-acks-{uuid.uuid4().hex[:8]}")
    connection = Connection(broker_url)
    with connection.Producer() as producer:
        producer.publish({"job": "x"}, routing_key=queue.name, declare=[queue])
    message = queue(connection.channel()).get(no_ack=False)
    assert message is not None
    return connection, message


def _request(message, acks: list) -> StageRequest:
    """A StageRequest around ``message`` (only what acknowledge/reject read), whose ack and
    reject callbacks are kombu's own, recorded in ``acks``."""
    request = StageRequest.__new__(StageRequest)
    request._message = message
    request.acknowledged = False
    request.id = "task-1"
    request._connection_errors = ()
    request._on_ack = lambda logger, errors: acks.append("ack") or message.ack_log_error(logger, errors)
    request._on_reject = lambda logger, errors, requeue: acks.append("reject")
    request.send_event = lambda *a, **k: None
    return request


def _unacked(broker_url: str, delivery_tag: str) -> bool:
    client = redis.Redis.from_url(broker_url)
    try:
        return client.hexists("unacked", delivery_tag)
    finally:
        client.close()


def _queued(broker_url: str, queue: str) -> int:
    client = redis.Redis.from_url(broker_url)
    try:
        return client.llen(queue)
    finally:
        client.close()


@pytest.mark.services
def test_a_live_channel_acknowledges(broker_url):
    connection, message = _received(broker_url)
    try:
        assert not channel_is_gone(message.channel)
        assert _unacked(broker_url, message.delivery_tag)
        acks: list = []
        _request(message, acks).acknowledge()
        assert acks == ["ack"] and not _unacked(broker_url, message.delivery_tag)
        assert _queued(broker_url, message.delivery_info["routing_key"]) == 0
    finally:
        connection.close()


@pytest.mark.services
def test_a_channel_closed_by_a_reconnect_is_left_alone(broker_url):
    connection, message = _received(broker_url)
    connection.close()  # what the consumer does to the old connection when the broker went away
    assert channel_is_gone(message.channel)
    acks: list = []
    request = _request(message, acks)
    request.acknowledge()
    request.acknowledge()  # settled once: nothing more happens
    assert acks == [] and request.acknowledged
    # The message was not settled by us: kombu handed it back to its queue when the connection
    # closed (after a broker restart it is handed back after the visibility timeout, or was lost
    # with the restart, and the sweeper resends the stage).
    assert not _unacked(broker_url, message.delivery_tag)
    assert _queued(broker_url, message.delivery_info["routing_key"]) == 1


@pytest.mark.services
def test_rejecting_on_a_dead_channel_is_skipped_too(broker_url):
    connection, message = _received(broker_url)
    connection.close()
    acks: list = []
    request = _request(message, acks)
    request.reject(requeue=True)
    assert acks == [] and request.acknowledged


def test_a_transport_without_its_client_counts_as_gone():
    # The state of the failing acknowledgement: the channel's transport lost its connection
    # object (``conninfo.hostname`` on None in kombu's Redis transport).
    class Transport:
        client = None

    class Channel:
        closed = False
        connection = Transport()

    assert channel_is_gone(Channel())
    Channel.connection.client = object()
    assert not channel_is_gone(Channel())


def test_closing_a_lost_connection_survives_kombus_missing_client(caplog):
    # Celery collects a lost connection, then closes it; kombu's Redis channel then builds a new
    # client from the dropped transport link and fails with this AttributeError, which stopped
    # the worker. StageConsumer's close lets that one go; connection errors still propagate to
    # Celery's own handling.
    from kombu.exceptions import OperationalError

    from worker.celery_app import _close_ignoring_a_dropped_transport

    calls = []

    def failing_close():
        calls.append("close")
        raise AttributeError("'NoneType' object has no attribute 'hostname'")

    _close_ignoring_a_dropped_transport(failing_close)()
    assert calls == ["close"] and "could not hand its unacknowledged messages back" in caplog.text

    def refused():
        raise OperationalError("Error 111 connecting")

    with pytest.raises(OperationalError):
        _close_ignoring_a_dropped_transport(refused)()


def test_the_worker_uses_the_stage_consumer_and_request():
    from celery.utils.imports import symbol_by_name

    from worker.celery_app import StageConsumer, app
    from worker.tasks import STAGE_TASKS

    assert symbol_by_name(app.conf.worker_consumer) is StageConsumer
    assert all(task.Request is StageRequest for task in STAGE_TASKS.values())
