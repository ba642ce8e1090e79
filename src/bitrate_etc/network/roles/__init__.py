"""The roles of a networked loop, one module each: plant, sensor, controller, channel, injector.

Each process binds one UDP endpoint (``--listen``) and knows its peers' addresses
(``--peer ROLE=HOST:PORT``):

=========== ================== =================================================
role        peers              what it does
=========== ================== =================================================
plant       sensor, controller integrates the loop exactly (:class:`PlantCore`); serves
                               the sensor its state; applies the controller's x̂
sensor      plant, channel     :class:`~bitrate_etc.network.nodes.SensorNode`: trigger,
                               bits, encoder; DATA frames out, ACK frames in
channel     sensor, controller :class:`~bitrate_etc.network.emulator.ChannelEmulator`
                               both ways (DATA forward, ACK back); logs every frame
controller  channel, plant     :class:`~bitrate_etc.network.nodes.ControllerNode`:
                               frames in, x̂ to the plant, ACK frames back
injector    sensor, controller a third party (``--inject``): forged frames and replays
                               of the frames the channel copies to it (its ``tap``)
=========== ================== =================================================

The plant–sensor and controller–plant links are local and not rate-limited (the paper's
sensor reads x; its actuator applies u = K x̂); they carry JSON messages sealed by
:class:`~bitrate_etc.network.link.Link` (tag, session, sender, receiver, sequence
number). The sensor–channel–controller path carries frames
(:mod:`bitrate_etc.network.frame`).

**The virtual clock.** Time advances by messages: every message on the frame path carries
its virtual time (the send time t_k of a DATA frame, the arrival time the channel's model
gives it, the time of the ACK). The sensor asks the plant to run the event detector over
its exact flow with the encoder's bound state, so the same detector on the same flow
finds the same events as :func:`bitrate_etc.simulate`; the channel delivers each frame at
its model time (t_k + Δ(p) without faults); the controller decodes at that time and sends
its x̂ to the plant; the plant applies the jump before it serves the next event.

Each module holds its role's asyncio mains (virtual clock, wall clock, recovery) over a
:class:`~bitrate_etc.network.node.Node`; :func:`bitrate_etc.network.processes.run_node`
picks one.
"""
