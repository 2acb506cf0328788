// The key bindings, one table for the handler and the help dialog. Bindings listen on the
// window, whatever has focus; STOP keys are harmless to press by accident (they only stop).

export const BINDINGS = [
  { keys: ['Escape'], label: 'Esc', action: 'stop', help: 'STOP ALL MOTION (software), from anywhere' },
  { keys: [' '], label: 'Space', action: 'stop', help: 'STOP ALL MOTION (software), from anywhere' },
  { keys: ['ArrowLeft'], label: '←', action: 'jog', axis: 0, sign: -1, help: 'jog the tool −x by the step' },
  { keys: ['ArrowRight'], label: '→', action: 'jog', axis: 0, sign: 1, help: 'jog the tool +x by the step' },
  { keys: ['ArrowUp'], label: '↑', action: 'jog', axis: 1, sign: -1, help: 'jog the tool −y by the step' },
  { keys: ['ArrowDown'], label: '↓', action: 'jog', axis: 1, sign: 1, help: 'jog the tool +y by the step' },
  { keys: ['PageUp'], label: 'PgUp', action: 'jog', axis: 2, sign: 1, help: 'jog the tool up (+z) by the step' },
  { keys: ['PageDown'], label: 'PgDn', action: 'jog', axis: 2, sign: -1, help: 'jog the tool down (−z) by the step' },
  { keys: ['+', '='], label: '+', action: 'focus', sign: 1, help: 'focus up by the step' },
  { keys: ['-', '_'], label: '−', action: 'focus', sign: -1, help: 'focus down by the step' },
  { keys: ['f'], label: 'F', action: 'fit', help: 'fit the image to the view' },
  { keys: ['?'], label: '?', action: 'help', help: 'show these bindings' },
];

export function bindingFor(key) {
  return BINDINGS.find((b) => b.keys.includes(key));
}

export function helpRows() {
  return BINDINGS.map((b) => [b.label, b.help]);
}
