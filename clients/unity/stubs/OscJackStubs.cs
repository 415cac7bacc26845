// STUBS, not OscJack: the OscJack (keijiro/OscJack) API that GesturecastOscReceiver.cs uses, declared so it
// compiles with Mono's mcs outside Unity. Instead of a socket, the stub server records the last instance so
// ReceiverCheck.cs can hand it messages (Receive), and it ends its "receive loop" on an exception escaping a
// callback, as OscJack 2.0's OscServer.ServerLoop does (it logs the exception and breaks out of the loop, so
// nothing more is received until the server is recreated). Signatures follow OscJack's public API.

using System;
using System.Collections.Generic;

namespace OscJack
{
    public sealed class OscDataHandle
    {
        readonly object[] _values; // stub only: the message's arguments (int, float or string)

        public OscDataHandle(params object[] values) { _values = values; }

        // stub only: an argument that throws when read, as OscJack's getters do for a datagram whose type tags
        // promise more data than arrived (they read past the shared 4096-byte buffer)
        public static readonly object Truncated = new object();

        object Value(int index)
        {
            if (_values[index] == Truncated) throw new IndexOutOfRangeException("Index was outside the bounds of the array.");
            return _values[index];
        }

        public int GetElementCount() { return _values.Length; }

        public int GetElementAsInt(int index)
        {
            if (index >= _values.Length) return 0;
            var value = Value(index);
            if (value is int) return (int)value;
            if (value is float) return (int)(float)value;
            return 0;
        }

        public float GetElementAsFloat(int index)
        {
            if (index >= _values.Length) return 0f;
            var value = Value(index);
            if (value is float) return (float)value;
            if (value is int) return (int)value;
            return 0f;
        }

        public string GetElementAsString(int index)
        {
            if (index >= _values.Length) return "";
            var value = Value(index);
            return value is string ? (string)value : value.ToString();
        }
    }

    public sealed class OscMessageDispatcher
    {
        public delegate void MessageCallback(string address, OscDataHandle data);

        readonly Dictionary<string, MessageCallback> _callbacks = new Dictionary<string, MessageCallback>();

        public void AddCallback(string address, MessageCallback callback)
        {
            MessageCallback existing;
            _callbacks[address] = _callbacks.TryGetValue(address, out existing) ? existing + callback : callback;
        }

        public void RemoveCallback(string address, MessageCallback callback)
        {
            MessageCallback existing;
            if (_callbacks.TryGetValue(address, out existing)) _callbacks[address] = existing - callback;
        }

        public void Dispatch(string address, OscDataHandle data) // stub only (internal in OscJack)
        {
            MessageCallback callback;
            if (_callbacks.TryGetValue(address, out callback) && callback != null) callback(address, data);
        }
    }

    public sealed class OscServer : IDisposable
    {
        public static OscServer LastCreated; // stub only

        public OscServer(int listenPort)
        {
            Port = listenPort;
            MessageDispatcher = new OscMessageDispatcher();
            LastCreated = this;
        }

        public int Port { get; private set; } // stub only
        public OscMessageDispatcher MessageDispatcher { get; private set; }
        public bool Disposed { get; private set; } // stub only

        public void Dispose() { Disposed = true; }

        public bool LoopEnded { get; private set; } // stub only: an exception escaped a callback

        public void Receive(string address, OscDataHandle data) // stub only: one datagram through the receive loop
        {
            if (LoopEnded || Disposed) return;
            try
            {
                MessageDispatcher.Dispatch(address, data);
            }
            catch (Exception e)
            {
                Console.WriteLine("OscServer receive loop ended: " + e);
                LoopEnded = true;
            }
        }
    }
}
