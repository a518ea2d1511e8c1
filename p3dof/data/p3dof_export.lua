-- p3dof exporter for DCS World: sends your own aircraft's state over UDP to p3dof
-- (p3dof run --source dcs://0.0.0.0:7788 ...). Written for p3dof; MIT licence like p3dof.
--
-- Install (see docs/telemetry.md, "DCS World"):
--   1. copy this file to   %USERPROFILE%\Saved Games\DCS\Scripts\p3dof_export.lua
--      (`p3dof dcs-export --to "%USERPROFILE%\Saved Games\DCS\Scripts"` does it);
--   2. add this line at the end of  %USERPROFILE%\Saved Games\DCS\Scripts\Export.lua
--      (create the file if it does not exist):
--        dofile(lfs.writedir()..[[Scripts\p3dof_export.lua]])
--   3. change P3DOF_HOST below if p3dof runs on another computer.
-- Other exporters (TacView, SimShaker, ...) keep working: their callbacks are chained.
--
-- Datagram (text, space separated, one per frame at most every P3DOF_INTERVAL s of wall time):
--   "p3dof-dcs 1 T LAT LON ALT HEADING PITCH BANK TAS"
--   T model time [s] (stops while paused), LAT/LON [deg], ALT [m above sea level],
--   HEADING (true, clockwise from north), PITCH (nose up +), BANK (right wing down +) [rad]
--   from LoGetSelfData(), TAS true airspeed [m/s] from LoGetTrueAirSpeed().
--   "p3dof-dcs 1 menu" when there is no own aircraft (menus, spectator).

local P3DOF_HOST = "127.0.0.1"
local P3DOF_PORT = 7788
local P3DOF_INTERVAL = 0.01

do
  package.path = package.path .. ";.\\LuaSocket\\?.lua"
  package.cpath = package.cpath .. ";.\\LuaSocket\\?.dll"
  local socket = require("socket")
  local udp = nil
  local last_sent = 0
  local prev_start, prev_after, prev_stop = LuaExportStart, LuaExportAfterNextFrame, LuaExportStop

  LuaExportStart = function()
    if prev_start then prev_start() end
    udp = socket.udp()
    udp:settimeout(0)
    udp:setpeername(P3DOF_HOST, P3DOF_PORT)
  end

  LuaExportAfterNextFrame = function()
    if prev_after then prev_after() end
    if not udp then return end
    local now = socket.gettime()
    if now - last_sent < P3DOF_INTERVAL then return end
    last_sent = now
    local s = LoGetSelfData()
    if s == nil or s.LatLongAlt == nil then
      udp:send("p3dof-dcs 1 menu")
      return
    end
    local tas = LoGetTrueAirSpeed() or 0
    udp:send(string.format("p3dof-dcs 1 %.9f %.12f %.12f %.6f %.9f %.9f %.9f %.3f",
      LoGetModelTime(), s.LatLongAlt.Lat, s.LatLongAlt.Long, s.LatLongAlt.Alt,
      s.Heading, s.Pitch, s.Bank, tas))
  end

  LuaExportStop = function()
    if prev_stop then prev_stop() end
    if udp then udp:close() end
    udp = nil
  end
end
