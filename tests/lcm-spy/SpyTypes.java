// SpyTypes FILE — decode LCM messages the way lcm-spy does: find each message's class by its
// fingerprint in lcm.spy.LCMTypeDatabase (which scans the CLASSPATH, as lcm-spy does), decode it,
// and print "class field=value ..." for its scalar fields. FILE holds records of a 4-byte
// big-endian length and that many bytes of an encoded message. Used by
// tests/host/test_lcm_types.py to check that the jar `make lcm-spy` builds is what lcm-spy needs.
import java.io.DataInputStream;
import java.io.FileInputStream;
import java.lang.reflect.Field;
import java.lang.reflect.Modifier;
import java.nio.ByteBuffer;

public class SpyTypes {
    public static void main(String[] args) throws Exception {
        lcm.spy.LCMTypeDatabase db = new lcm.spy.LCMTypeDatabase();
        try (DataInputStream in = new DataInputStream(new FileInputStream(args[0]))) {
            while (in.available() > 0) {
                byte[] data = new byte[in.readInt()];
                in.readFully(data);
                long fp = ByteBuffer.wrap(data, 0, 8).getLong();
                Class<?> cls = db.getClassByFingerprint(fp);
                if (cls == null) {
                    System.out.println("unknown " + Long.toHexString(fp));
                    continue;
                }
                Object msg = cls.getConstructor(byte[].class).newInstance((Object) data);
                StringBuilder sb = new StringBuilder(cls.getName());
                for (Field f : cls.getFields()) {
                    if (Modifier.isStatic(f.getModifiers()) || f.getType().isArray()
                        || !(f.getType().isPrimitive() || f.getType() == String.class)) {
                        continue;
                    }
                    sb.append(' ').append(f.getName()).append('=').append(f.get(msg));
                }
                System.out.println(sb);
            }
        }
    }
}
