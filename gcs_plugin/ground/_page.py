"""The operator page (one self-contained HTML document, no external resources)."""

PAGE = r"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>UAS payload ground view</title>
<style>
body{font:14px system-ui,sans-serif;margin:0;background:#11151a;color:#dde}
header{padding:6px 12px;background:#1d2530;display:flex;gap:16px;align-items:center}
main{display:grid;grid-template-columns:1fr 380px;gap:10px;padding:10px}
.card{background:#1a2028;border-radius:6px;padding:8px;margin-bottom:10px}
.vehicle h3{margin:0 0 4px 0}.alive{color:#5d5}.lost{color:#f55;font-weight:bold}
.kiv{color:#fb3;font-weight:bold}
.framebox{position:relative;display:inline-block;background:#000;min-width:346px;min-height:60px}
.framebox img{display:block;width:100%}.framebox svg{position:absolute;left:0;top:0;width:100%;height:100%}
rect.track{fill:none;stroke:#ff0;stroke-width:2}text.tl{fill:#ff0;font-size:12px}
.stale{color:#fb3;font-weight:bold}rect.track.stale{stroke:#888;stroke-dasharray:4 3}
text.tl.stale{fill:#888}circle.geo-track.stale{fill:#888}
#plan{width:100%;height:320px;background:#0b0f13}
polygon.fence{fill:rgba(255,80,80,.15);stroke:#f55}circle.geo-track{fill:#fd0}rect.uav{fill:#4cf}
li.alert{margin:4px 0;padding:4px;border-left:4px solid #f55;background:#231a1a;list-style:none}
li.alert.acked{border-color:#555;opacity:.6}ul{padding:0;margin:0}
button{background:#345;color:#fff;border:0;padding:3px 8px;border-radius:3px;cursor:pointer}
table.tracks td{padding:0 6px}
</style></head>
<body><header><b>UAS payload ground view</b><span id="summary">connecting...</span>
<button id="ackall">Acknowledge all</button></header>
<main><section><div id="vehicles"></div>
<div class="card"><h3>Plan view (local metres, north up)</h3><svg id="plan"></svg></div></section>
<section class="card"><h3>Alerts</h3><ul id="alerts"></ul></section></main>
<script>
const esc = s => String(s).replace(/[&<>"']/g, c => ({'&':'&amp;','<':'&lt;','>':'&gt;','"':'&quot;',"'":'&#39;'}[c]));
// a NaN on the payload arrives as null (or a field may be missing): shown as '-', and never
// thrown on, since a throw in poll() would stop the whole page updating
const fin = v => typeof v === 'number' && Number.isFinite(v);
const fx = (v, d, k = 1) => fin(v) ? (v * k).toFixed(d) : '-';
const frameSeq = {};
async function ack(body){
  await fetch('/api/ack',{method:'POST',headers:{'Content-Type':'application/json'},body:JSON.stringify(body)});
  poll();
}
document.getElementById('ackall').onclick = () => ack({all:true});
function vehicleCard(name, v){
  let el = document.querySelector(`.vehicle[data-vehicle="${CSS.escape(name)}"]`);
  if(!el){
    el = document.createElement('div'); el.className='card vehicle'; el.dataset.vehicle=name;
    el.innerHTML = `<h3>${esc(name)} <span class="presence"></span></h3><div class="health"></div>
      <div class="kiv"></div><div class="stale tracks-stale"></div>
      <div class="framebox"><img class="frame" alt="event frame"><svg class="boxes"></svg></div>
      <table class="tracks"></table>`;
    document.getElementById('vehicles').appendChild(el);
  }
  const pr = el.querySelector('.presence');
  // a token without messages (the payload's pipeline hung) is not a healthy payload, and
  // old reports and track lists are said to be old, not shown as they were
  const silent = v.alive && fin(v.silent_s);
  pr.textContent = v.alive ? (silent ? `ALIVE BUT SILENT FOR ${fx(v.silent_s, 0)} s` : 'ALIVE') : 'LOST';
  pr.className = 'presence ' + (v.alive && !silent ? 'alive' : 'lost');
  const h = v.health;
  el.querySelector('.health').textContent = (h && v.health_stale ? `STALE (report ${fx(v.health_age_s, 0)} s old): ` : '') + (h ? `events ${fx(h.event_rate_hz, 2, 1e-6)} Mev/s, discard ${fx(h.discard_fraction, 0, 100)} %, recorder ${h.recorder_state}, camera ${h.camera_state}, up ${fx(h.uptime_s, 0)} s (report ${fx(v.health_age_s, 1)} s ago)` : 'no health report yet');
  const old = v.tracks_stale && v.tracks.length > 0, st = old ? ' stale' : '';
  el.querySelector('.tracks-stale').textContent = old ? `STALE TRACKS: list of ${fx(v.tracks_age_s, 0)} s ago${v.alive ? '' : ' (payload lost)'}, last known positions` : '';
  const k = h && h.extra && h.extra.keep_in_view;  // the payload steering the vehicle
  el.querySelector('.kiv').textContent = (k && k.engaged) ? `KEEP-IN-VIEW ENGAGED: the payload steers the vehicle (${k.method}, ${k.state})` : '';
  const f = v.frame, img = el.querySelector('img.frame'), svg = el.querySelector('svg.boxes');
  if(f && frameSeq[name] !== f.seq){ frameSeq[name] = f.seq; img.src = `/api/frame?vehicle=${encodeURIComponent(name)}&seq=${f.seq}`; }
  const w = f ? f.image.width_px : 346, hh = f ? f.image.height_px : 260;
  svg.setAttribute('viewBox', `0 0 ${w} ${hh}`);
  const boxed = t => t.status!=='deleted' && Array.isArray(t.box_px) && t.box_px.length === 4 && t.box_px.every(fin);
  svg.innerHTML = v.tracks.filter(boxed).map(t => { const [x0,y0,x1,y1]=t.box_px;
    return `<rect class="track${st}" data-track="${t.track_id}" x="${x0}" y="${y0}" width="${x1-x0}" height="${y1-y0}"/>`+
           `<text class="tl${st}" x="${x0}" y="${Math.max(y0-3,10)}">#${t.track_id} ${t.status}</text>`; }).join('');
  el.querySelector('table.tracks').innerHTML = v.tracks.map(t => `<tr class="trow${st}" data-track="${t.track_id}"><td>#${t.track_id}</td><td>${esc(t.status)}</td>`+
     `<td>x ${fx(t.state && t.state[0], 0)} y ${fx(t.state && t.state[1], 0)} px</td><td>${t.geo ? fx(t.geo.lat_deg, 6)+', '+fx(t.geo.lon_deg, 6) : 'no fix'}</td><td>age ${fx(t.age_us, 1, 1e-6)} s</td></tr>`).join('');
}
function plan(s){
  const pts = [];
  for(const [name,v] of Object.entries(s.vehicles)) for(const t of v.tracks) if(t.geo && fin(t.geo.lat_deg) && fin(t.geo.lon_deg) && t.status!=='deleted') pts.push({name, t, lat:t.geo.lat_deg, lon:t.geo.lon_deg, stale:!!v.tracks_stale});
  const uavs = [];  // the drones themselves, from their health reports
  for(const [name,v] of Object.entries(s.vehicles)){ const q = v.health && v.health.vehicle_position;
    if(q && Number.isFinite(q.lat_deg) && Number.isFinite(q.lon_deg)) uavs.push({name, lat:q.lat_deg, lon:q.lon_deg}); }
  const all = pts.map(p=>[p.lat,p.lon]).concat(uavs.map(p=>[p.lat,p.lon]), ...s.fences.map(f=>f.polygon));
  const svg = document.getElementById('plan');
  if(!all.length){ svg.innerHTML = '<text x="10" y="20" fill="#888">no geolocated tracks</text>'; return; }
  const lat0 = all[0][0], lon0 = all[0][1], k = Math.cos(lat0*Math.PI/180)*111320;
  const en = ([la,lo]) => [(lo-lon0)*k, (la-lat0)*110540];
  const xy = all.map(en), xs = xy.map(p=>p[0]), ys = xy.map(p=>p[1]);
  const pad = 10, minx=Math.min(...xs)-pad, maxx=Math.max(...xs)+pad, miny=Math.min(...ys)-pad, maxy=Math.max(...ys)+pad;
  svg.setAttribute('viewBox', `${minx} ${-maxy} ${maxx-minx} ${maxy-miny}`);
  const r = (maxx-minx)/100;
  svg.innerHTML = s.fences.map(f => `<polygon class="fence" data-fence="${esc(f.name)}" points="${f.polygon.map(p=>{const [x,y]=en(p);return x+','+(-y);}).join(' ')}" stroke-width="${r/2}"/>`).join('') +
    uavs.map(p => { const [x,y]=en([p.lat,p.lon]); return `<rect class="uav" data-vehicle="${esc(p.name)}" x="${x-1.5*r}" y="${-y-1.5*r}" width="${3*r}" height="${3*r}"/>`+
      `<text x="${x+2*r}" y="${-y+4*r}" fill="#4cf" font-size="${4*r}">${esc(p.name)}</text>`; }).join('') +
    pts.map(p => { const [x,y]=en([p.lat,p.lon]); return `<circle class="geo-track${p.stale?' stale':''}" data-vehicle="${esc(p.name)}" data-track="${p.t.track_id}" cx="${x}" cy="${-y}" r="${r*1.5}"/>`+
      `<text x="${x+2*r}" y="${-y}" fill="${p.stale?'#888':'#fd0'}" font-size="${4*r}">${esc(p.name)} #${p.t.track_id}${p.stale?' (stale)':''}</text>`; }).join('');
}
// The list is rebuilt only when it changed, and Ack clicks are handled on the list itself:
// replacing it on every 400 ms poll could swallow an operator's click that straddled a poll.
let alertsHtml = null;
function alerts(s){
  const ul = document.getElementById('alerts');
  const html = s.alerts.slice().reverse().map(a => `<li class="alert${a.acked?' acked':''}" data-alert="${a.alert_id}">`+
    `<b>[${a.alert_id}] ${esc(a.rule)}</b> ${esc(a.text)} <small>${new Date(a.raised_ns/1e6).toLocaleTimeString()}</small> `+
    (a.acked ? '<span class="ackstate">acknowledged</span>' : `<button class="ack" data-alert="${a.alert_id}">Ack</button>`)+'</li>').join('');
  if (html !== alertsHtml) { ul.innerHTML = html; alertsHtml = html; }
  if (!ul.onclick) ul.onclick = e => {
    const b = e.target.closest('button.ack');
    if (b) ack({alert_id: Number(b.dataset.alert)});
  };
}
async function poll(){
  try{
    const s = await (await fetch('/api/state')).json();
    alerts(s);  // first: nothing a payload sent can keep the alerts from showing
    const broken = [];  // what could not be drawn this time, said in the header
    for(const [name,v] of Object.entries(s.vehicles)){
      try{ vehicleCard(name, v); }catch(e){ console.error(e); broken.push(`${name}: ${e}`); }
    }
    try{ plan(s); }catch(e){ console.error(e); broken.push(`plan view: ${e}`); }
    const n = Object.keys(s.vehicles).length, up = Object.values(s.vehicles).filter(v=>v.alive).length;
    document.getElementById('summary').textContent = `${up}/${n} payloads alive, ${s.unacked} unacknowledged alert(s)` +
      (s.bad_messages ? `, ${s.bad_messages} message(s) dropped (last: ${s.last_bad})` : '') +
      (broken.length ? ` -- NOT SHOWN: ${broken.join('; ')}` : '');
  }catch(e){ document.getElementById('summary').textContent = 'ground app unreachable: '+e; }
}
poll(); setInterval(poll, 400);
</script></body></html>
"""
