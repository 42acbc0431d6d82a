"""`elgar-phys perform` end to end on a tiny MIDI file (few IK iterations, to stay fast)."""

from __future__ import annotations

import mido
import numpy as np
import pytest
import soundfile

from elgar_phys.cli import main
from elgar_phys.motion.file import load_motion
from elgar_phys.synth.fingering import midi_to_hz

PITCHES = (50, 52, 54, 55, 57)  # D3 E3 F#3 G3 A3 in eighths at 100 bpm: 1.5 s


def _tiny_midi(path, tempo_bpm=100.0, tpb=480):
    track = mido.MidiTrack([mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(tempo_bpm))])
    for p in PITCHES:
        track.append(mido.Message("note_on", note=p, velocity=96, time=0))
        track.append(mido.Message("note_off", note=p, velocity=0, time=tpb // 2))
    f = mido.MidiFile(ticks_per_beat=tpb)
    f.tracks.append(track)
    f.save(str(path))
    return path


def test_perform_midi_writes_motion_and_audio(tmp_path, capsys):
    midi = _tiny_midi(tmp_path / "tiny.mid")
    out, wav = tmp_path / "motion.npz", tmp_path / "out.wav"
    rc = main(["perform", str(midi), "-o", str(out), "--audio", str(wav), "--iterations", "2",
               "--no-progress"])
    assert rc == 0
    m = load_motion(out)
    assert m.num_frames == 45 and m.fps == 30  # 5 notes x 0.3 s
    want = np.repeat(midi_to_hz(PITCHES), 9)
    assert np.all(m.f0 > 0)  # one phrase, no lifts
    assert np.abs(1200 * np.log2(m.f0 / want)).max() < 1.0
    # D0 E1 F#3 G4 on the D string, then the open A
    assert np.array_equal(m.contact_string, np.repeat([2, 3], [36, 9]))
    assert np.all(m.contact_fraction[:9] == 1) and np.all(m.contact_fraction[36:] == 1)
    assert np.all(m.contact_fraction[9:36] < 1)
    samples, sr = soundfile.read(str(wav))
    assert sr == 16000 and len(samples) == pytest.approx(45 / 30 * sr, abs=2)
    assert np.abs(samples).max() > 0.01
    assert "wrote" in capsys.readouterr().out


def test_perform_generated_piece(tmp_path):
    out = tmp_path / "gen.npz"
    assert main(["perform", "--generate", "0.5", "--seed", "3", "-o", str(out),
                 "--iterations", "1", "--no-progress"]) == 0
    assert load_motion(out).num_frames == 15


@pytest.mark.parametrize("argv, message", [
    (["--generate", "1", "x.mid"], "one of them"),
    ([], "one of them"),
    (["BAD"], "not a readable MIDI file"),
    (["--generate", "-1"], "SECONDS"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    bad = tmp_path / "bad.mid"
    bad.write_bytes(b"this is not midi")
    argv = [str(bad) if a == "BAD" else str(tmp_path / a) if a.endswith(".mid") else a
            for a in argv]
    (tmp_path / "x.mid").write_bytes(b"")
    rc = main(["perform", *argv, "-o", str(tmp_path / "m.npz")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[0]
    assert not (tmp_path / "m.npz").exists()


def test_perform_refuses_to_overwrite_the_score(tmp_path, capsys):
    midi = _tiny_midi(tmp_path / "tiny.mid")
    assert main(["perform", str(midi), "-o", str(midi)]) == 2
    assert "overwrite" in capsys.readouterr().err
