"""What both ends of the wire must agree on besides the keys and the payloads.

Resending after a reconnection
------------------------------
The medium keeps, per robot, the last :data:`RESEND_BATCHES` inbox batches the robot has not
confirmed by answering, and sends them again when the robot's token comes back within the
grace period. The robot, in turn, remembers the last ticks of as many batches (to recognise a
batch sent again) and holds at most as many batches that arrive ahead of a missing one: more
ahead than the medium can resend is no batch of the medium's.

The end of a run: scored fixes and acknowledgements
---------------------------------------------------
The medium owns ground truth, so it scores every fix once (``fix/<robot>``, a
:class:`swarm.core.evaluate.FixRecord`) and its consumers (the launcher, the recorder) never
join truth and poses themselves:

1. Every fix a robot publishes (``pose/<robot>``) is announced by the count in its replies
   (``Reply.fixes``). The medium joins each fix with the truth of its tick, publishes the
   record on ``fix/<robot>`` and counts it; a fix sent again after a reconnection is scored once.
2. Once the run is over, the medium publishes its final status (a state of
   :data:`swarm.core.messages.END_STATES`) only after every fix the live robots' replies
   counted has been scored and published. The status's ``scored`` map says how many records it
   published per robot; since everything the medium publishes leaves on one session, in order,
   a consumer holding the final status has (or is about to have) every record it counts.
3. A consumer answers every final status it receives with the counts it holds
   (``ack/<service>``, complete or short), and once more when its :class:`ScoredFixes`
   ``.complete(status["scored"])`` becomes true. A short answer makes the medium send that
   consumer's missing robots' records again, then the final status: records lost on the way (a
   router restart drops what is in flight) come again until the answer is complete.
4. The medium is told which consumers to wait for (``--ack-from``: the recorder; the launcher
   waits for its own fixes before it sends shutdown). Until every awaited consumer has
   answered complete, it repeats the final status every STATUS_INTERVAL_S, so that neither end
   waits for a message the other sent into an outage. After the launcher's shutdown it exits
   only once every awaited consumer has answered complete, or has gone (its liveliness token is
   gone: a consumer that died is not waited for). No timer decides the outcome: liveliness does.

:class:`ScoredFixes` is :class:`swarm.core.evaluate.ScoredFixes`.
"""

from __future__ import annotations

#: Inbox batches per robot the medium keeps to send again, and the robot recognises or holds.
RESEND_BATCHES = 16
