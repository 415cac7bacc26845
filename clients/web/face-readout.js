// The face readout: a row of small bars in the panel, one per expression worth watching (the mouth opening,
// the five VRM vowels and the blink), set from every frame that carries a face (GCF2). The row is hidden for a
// stream without a face (GCF1 frames, a server started with --no-face), so nothing of it shows then.

// [channel (the hello's face name), label], in the order shown.
const CHANNELS = [["mouthOpen", "open"], ["aa", "aa"], ["ih", "ih"], ["ou", "ou"], ["ee", "ee"], ["oh", "oh"], ["blink", "blink"]];

/** One labelled bar: returns its element and the fill whose height shows the value. */
function makeBar(channel, label) {
  const bar = document.createElement("span");
  bar.className = "face-bar";
  bar.dataset.name = channel;
  bar.title = channel;
  const level = document.createElement("span");
  level.className = "level";
  const fill = document.createElement("span");
  level.append(fill);
  bar.append(level, label);
  return { bar, fill };
}

export class FaceReadout {
  /** `row` is shown only while the stream has a face; `bars` holds the bars. */
  constructor(row, bars) {
    this.row = row;
    this.container = bars;
    this.bars = []; // {index (in the frame's face), fill}
    this.frame = null; // the last frame shown
    this.updates = 0;
  }

  /** A new stream's face channels (the hello's names; none: hidden). */
  setChannels(names) {
    const made = CHANNELS.filter(([channel]) => names.includes(channel))
      .map(([channel, label]) => ({ index: names.indexOf(channel), ...makeBar(channel, label) }));
    this.container.replaceChildren(...made.map(({ bar }) => bar));
    this.bars = made.map(({ index, fill }) => ({ index, fill }));
    this.row.hidden = made.length === 0;
    this.frame = null;
  }

  /** Show a frame's values, once per frame (the page redraws more often than frames arrive). */
  show(frame) {
    if (!frame || frame === this.frame || this.bars.length === 0 || frame.face.length === 0) return;
    this.frame = frame;
    for (const { index, fill } of this.bars) {
      fill.style.height = `${(100 * Math.min(1, Math.max(0, frame.face[index]))).toFixed(0)}%`;
    }
    this.updates += 1;
  }
}
