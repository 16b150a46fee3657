-- deckland_guard.lua: the autopilot's own climb when deckland's setpoints stop.
--
-- deckland flies ArduCopter in GUIDED with SET_POSITION_TARGET_LOCAL_NED from its mavlink-gateway (at least 20 Hz).
-- If the gateway dies or stalls low over a heaving deck, ArduCopter flies the last setpoint for GUID_TIMEOUT and then
-- holds its position: over the sea while the ship sails on, and the rising deck meets it. Nothing on the companion
-- computer can help then, so this script, on the autopilot, climbs away instead: when no setpoint came for
-- DKG_STALE_MS, DKG_CLIMB_MPS straight up for DKG_CLIMB_M, keeping the horizontal velocity it had (the ship's, near
-- the deck) for DKG_FOLLOW_S, its heading held, until setpoints from the gateway come back (then it lets go at
-- once). Setpoints from any other system (a GCS on the forward) do not count: only SYSID_MYGCS, which deckland sets
-- to the gateway.
--
-- Install: copy to the autopilot's APM/scripts/ and set SCR_ENABLE 1 (deploy/ardupilot/deckland-vehicle.parm), reboot.
-- deckland's emulation runs this very file (services/sim/scripting.py); tests/test_guard_script.py flies it.

local GUIDED = 4
local SET_POSITION_TARGET_LOCAL_NED = 84
local PERIOD_MS = 50      -- 20 Hz, the gateway's minimum setpoint rate
local SEV_WARNING, SEV_INFO = 4, 6

-- the tunables, as autopilot parameters (DKG_*: a GCS shows and sets them; read every tick, so a change counts at once)
local PARAM_TABLE_KEY = 86
local DEFAULTS = {
  {"STALE_MS", 300},      -- six missed setpoints (ArduCopter itself flies one for GUID_TIMEOUT, 1 s on deckland's)
  {"CLIMB_MPS", 2.0},     -- faster than the deck heaves up at sea state 5 (about 1.5 m/s at its peaks)
  {"CLIMB_M", 5.0},       -- above the height where the setpoints stopped: clear of a 2 m heave crest
  {"FOLLOW_S", 10.0},     -- keep the ship's velocity this long, then hover
}
assert(param:add_table(PARAM_TABLE_KEY, "DKG_", #DEFAULTS), "deckland guard: could not add the DKG_ parameters")
for i, d in ipairs(DEFAULTS) do
  assert(param:add_param(PARAM_TABLE_KEY, i, d[1], d[2]), "deckland guard: could not add DKG_" .. d[1])
end
local function get(name)
  return param:get("DKG_" .. name)
end

mavlink:init(10, 1)
mavlink:register_rx_msgid(SET_POSITION_TARGET_LOCAL_NED)

local last_ms = nil       -- last setpoint from the gateway while flying GUIDED (nil: none yet since arming)
local engaged = nil       -- {t0_ms, down0_m, vn, ve, yaw_deg} while climbing

-- sysid of a mavlink_message_t as receive_chan() gives it: one byte at offset 8 (ArduPilot up to 4.6, 291 bytes) or
-- four (MAVLink 2.1 layout, 298 bytes)
local function sender(msg)
  if #msg >= 298 then
    return string.unpack("<I4", msg, 8)
  end
  return string.unpack("<B", msg, 8)
end

local function drain(now_ms, gcs_id)
  local fresh = false
  while true do
    local msg = mavlink:receive_chan()
    if msg == nil then
      return fresh
    end
    if sender(msg) == gcs_id then
      last_ms, fresh = now_ms, true
    end
  end
end

local function climb(now_ms)
  local e = engaged
  local pos = ahrs:get_relative_position_NED_origin()
  local climbed = pos and (e.down0_m - pos:z()) or 0.0
  local vel, acc = Vector3f(), Vector3f()
  if (now_ms - e.t0_ms) / 1000.0 < get("FOLLOW_S") then
    vel:x(e.vn)
    vel:y(e.ve)
  end
  if climbed < get("CLIMB_M") then
    vel:z(-get("CLIMB_MPS"))
  end
  vehicle:set_target_velaccel_NED(vel, acc, true, e.yaw_deg, false, 0, false)
end

local function engage(now_ms)
  local pos = ahrs:get_relative_position_NED_origin()
  local vel = ahrs:get_velocity_NED()
  engaged = {t0_ms = now_ms, down0_m = pos and pos:z() or 0.0, vn = vel and vel:x() or 0.0,
             ve = vel and vel:y() or 0.0, yaw_deg = math.deg(ahrs:get_yaw_rad())}
  gcs:send_text(SEV_WARNING, string.format("deckland guard: no setpoints %.1f s, climbing %g m",
                                           (now_ms - last_ms) / 1000.0, get("CLIMB_M")))
end

local function update()
  local now_ms = millis():tofloat()
  local fresh = drain(now_ms, param:get("SYSID_MYGCS"))
  local flying = arming:is_armed() and vehicle:get_likely_flying() and vehicle:get_mode() == GUIDED
  if not flying then
    if not arming:is_armed() then
      last_ms = nil
    end
    engaged = nil
    return update, PERIOD_MS
  end
  if engaged and fresh then
    engaged = nil
    gcs:send_text(SEV_INFO, "deckland guard: setpoints back, released")
  elseif not engaged and last_ms and now_ms - last_ms > get("STALE_MS") then
    engage(now_ms)
  end
  if engaged then
    climb(now_ms)
  end
  return update, PERIOD_MS
end

gcs:send_text(SEV_INFO, "deckland guard: watching the gateway's setpoints")
return update, PERIOD_MS
