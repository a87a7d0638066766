-- Wireshark dissector for teleop-emulator captures (`teleop channel --pcap FILE`).
--
-- Two layers (netem/trace.py documents both):
--   * the pseudo-header of the emulated link, link type LINKTYPE_USER0 (147), 24 bytes, big-endian:
--     version u8, direction u8 (0 m2s, 1 s2m), fate u8, flags u8 (1 last attempt, 2 delivered),
--     attempt u16 (0: dropped at the queue), attempts u16, rx_dBm f32, ack_dBm f32, t_enqueue_ns u64;
--   * the emulator's wire format (common/wire.py, version 3), 48 bytes, little-endian: magic "TE",
--     version u8, type u8 (1 master state, 2 slave state, 3 fate notice), seq u32, t_send_ns i64,
--     t_tick_s f64 (the sender's intended tick), t_due_s f64 (the intended arrival), two f64
--     (master: x_m m, v_m m/s; slave: x_s m, F_s N; fate notice: 1 dropped / 0 held, 0), then zero padding
--     up to the run's traffic.payload_B (state datagrams only). Registered on UDP ports 47101-47104 too, the
--     testbed's defaults, so a loopback capture of `teleop run` decodes as well.
--
-- Use: wireshark -X lua_script:tools/teleop.lua run.pcap
--      tshark -X lua_script:tools/teleop.lua -r run.pcap -Y "teleop.fate != 0"   (the drops)

local FATES = { [0] = "delivered", [1] = "queue", [2] = "retries", [3] = "collision", [4] = "phy" }
local DIRS = { [0] = "master->slave", [1] = "slave->master" }
local TYPES = { [1] = "MASTER_STATE", [2] = "SLAVE_STATE", [3] = "FATE_NOTICE" }

-- the wire format -------------------------------------------------------------------------------
local wire = Proto("teleop_wire", "teleop-emulator wire format")
local wf = {
  magic = ProtoField.string("teleop_wire.magic", "Magic"),
  version = ProtoField.uint8("teleop_wire.version", "Version"),
  type = ProtoField.uint8("teleop_wire.type", "Type", base.DEC, TYPES),
  seq = ProtoField.uint32("teleop_wire.seq", "Sequence"),
  t_send = ProtoField.int64("teleop_wire.t_send_ns", "Send time (ns, sender's CLOCK_MONOTONIC)"),
  t_tick = ProtoField.double("teleop_wire.t_tick_s", "Intended tick (s since the run's epoch)"),
  t_due = ProtoField.double("teleop_wire.t_due_s", "Intended arrival (s since the run's epoch)"),
  x = ProtoField.double("teleop_wire.x_m", "Position (m)"),
  v = ProtoField.double("teleop_wire.v_m_per_s", "Velocity (m/s)"),
  f = ProtoField.double("teleop_wire.f_s_N", "Force F_s (N)"),
}
wire.fields = { wf.magic, wf.version, wf.type, wf.seq, wf.t_send, wf.t_tick, wf.t_due, wf.x, wf.v, wf.f }

function wire.dissector(buf, pinfo, tree)
  if buf:len() < 16 then return 0 end
  pinfo.cols.protocol = "TELEOP"
  local t = tree:add(wire, buf(0, math.min(buf:len(), 48)), "teleop wire format")
  t:add(wf.magic, buf(0, 2))
  t:add(wf.version, buf(2, 1))
  local mtype = buf(3, 1):uint()
  t:add(wf.type, buf(3, 1))
  t:add_le(wf.seq, buf(4, 4))
  t:add_le(wf.t_send, buf(8, 8))
  if buf:len() >= 48 then
    t:add_le(wf.t_tick, buf(16, 8))
    t:add_le(wf.t_due, buf(24, 8))
    t:add_le(wf.x, buf(32, 8))
    if mtype == 1 then t:add_le(wf.v, buf(40, 8)) else t:add_le(wf.f, buf(40, 8)) end
  end
  pinfo.cols.info:append(string.format(" %s seq %d", TYPES[mtype] or "?", buf(4, 4):le_uint()))
  return buf:len()
end

-- the pseudo-header of the emulated link --------------------------------------------------------
local link = Proto("teleop", "teleop-emulator emulated link")
local lf = {
  version = ProtoField.uint8("teleop.version", "Pseudo-header version"),
  direction = ProtoField.uint8("teleop.direction", "Direction", base.DEC, DIRS),
  fate = ProtoField.uint8("teleop.fate", "Fate of the packet", base.DEC, FATES),
  flags = ProtoField.uint8("teleop.flags", "Flags", base.HEX),
  last = ProtoField.bool("teleop.last", "Last attempt", 8, nil, 0x01),
  delivered = ProtoField.bool("teleop.delivered", "This attempt delivered it", 8, nil, 0x02),
  attempt = ProtoField.uint16("teleop.attempt", "Attempt (0: dropped at the queue)"),
  attempts = ProtoField.uint16("teleop.attempts", "Attempts in all"),
  rx = ProtoField.float("teleop.rx_dbm", "DATA received power (dBm)"),
  ack = ProtoField.float("teleop.ack_dbm", "ACK received power (dBm)"),
  t_enq = ProtoField.uint64("teleop.t_enqueue_ns", "Offered at (run ns)"),
}
link.fields = { lf.version, lf.direction, lf.fate, lf.flags, lf.last, lf.delivered, lf.attempt, lf.attempts,
                lf.rx, lf.ack, lf.t_enq }

function link.dissector(buf, pinfo, tree)
  if buf:len() < 24 then return 0 end
  pinfo.cols.protocol = "TELEOP"
  local t = tree:add(link, buf(0, 24), "teleop emulated link")
  t:add(lf.version, buf(0, 1))
  t:add(lf.direction, buf(1, 1))
  t:add(lf.fate, buf(2, 1))
  local ft = t:add(lf.flags, buf(3, 1))
  ft:add(lf.last, buf(3, 1))
  ft:add(lf.delivered, buf(3, 1))
  t:add(lf.attempt, buf(4, 2))
  t:add(lf.attempts, buf(6, 2))
  t:add(lf.rx, buf(8, 4))
  t:add(lf.ack, buf(12, 4))
  t:add(lf.t_enq, buf(16, 8))
  local fate = buf(2, 1):uint()
  pinfo.cols.info:set(string.format("%s attempt %d/%d %s", DIRS[buf(1, 1):uint()] or "?", buf(4, 2):uint(),
                                    buf(6, 2):uint(), FATES[fate] or "?"))
  wire.dissector:call(buf(24):tvb(), pinfo, tree)
  return buf:len()
end

local encap = DissectorTable.get("wtap_encap")
encap:add(wtap.USER0, link)
local udp = DissectorTable.get("udp.port")
for port = 47101, 47104 do udp:add(port, wire) end
